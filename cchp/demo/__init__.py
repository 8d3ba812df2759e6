"""The end-to-end demo: stages, resumable runner, report."""
