"""collect: cameras, calibration, detections, the box, and the MCAP recording format (the first stage).

What other stages may use (everything else in ``collect`` is private to it):

- recordings: :class:`Recording`, :class:`RecordingWriter`, :func:`open_recording`, :class:`Message`,
  :class:`RecordingError`; the stream readers ``read_*`` (:mod:`collect.streams`); :mod:`topics`;
  :func:`joint_state_message` (:mod:`collect.messages`);
- the capture loop for live consumers: :func:`record`, :class:`RecorderConfig`, :class:`PairResult`
  (:mod:`collect.recorder`), and the rig options every live command shares: :func:`add_rig_options`,
  :func:`open_rig`, :func:`status_printer`, :func:`stop_on_signals` (:mod:`collect.cli_rig`);
  :func:`health_message`;
- the cue protocol: :class:`Protocol`, :class:`CueSpec`, :class:`Motion`, :func:`default_protocol`,
  :func:`all_type1`, :func:`all_type2`; the running schedule :class:`CueScheduler` (``record(schedule=...)``,
  cues appended to a running session), :class:`ScheduledCue` and the cue page :class:`CueDisplay`
  (:mod:`collect.cue_display`);
- the simulated live rig (:mod:`collect.synth.live_rig`): :func:`simulated_rig`, :class:`SimulatedRig`,
  :class:`LiveUser` (a simulated user reacting to the cue events);
- the live view in Foxglove (:mod:`collect.foxglove_live`): :func:`add_foxglove_options`,
  :func:`foxglove_from_args`, :func:`foxglove_server`, :class:`FoxgloveTap` (a ``tap`` for the writer);
- geometry: :func:`triangulate` ((C, N, 2) pixels -> (N, 3) metres, world frame); the hand skeleton
  :data:`BONES`; :func:`frame_view` (points a viser page's camera at what it shows);
- the synthetic benchmark (:mod:`collect.synth`): :func:`generate` (its sizes :class:`GeneratorConfig`),
  :class:`GenerateResult`, :data:`GENERATOR_VERSION`, :func:`default_rig`, :class:`SensingSpec`, :func:`sense_hand`,
  :class:`SimulatedUser`, :func:`sample_users`, the style families :data:`FAMILIES` (the default cycle),
  :data:`CONTEXT_FAMILIES` (maps only a user's own clips reveal) and :data:`ALL_FAMILIES`.
"""

from cchp.core.public import lazy_getattr

_PUBLIC = {
    "BONES": "collect.hand_topology",
    "BoxTrackArrays": "collect.streams", "CueEvent": "collect.streams", "read_box_track": "collect.streams",
    "read_cues": "collect.streams", "read_hand2d": "collect.streams", "read_hand3d": "collect.streams",
    "read_truth_hand": "collect.streams", "read_truth_style": "collect.streams", "read_truth_twist": "collect.streams",
    "CueSpec": "collect.protocol", "Motion": "collect.protocol", "Protocol": "collect.protocol",
    "all_type1": "collect.protocol", "all_type2": "collect.protocol", "default_protocol": "collect.protocol",
    "GENERATOR_VERSION": "collect.synth.generate", "GenerateResult": "collect.synth.generate",
    "GeneratorConfig": "collect.synth.generate", "generate": "collect.synth.generate", "default_rig": "collect.synth.rig", "SensingSpec": "collect.synth.sensing",
    "sense_hand": "collect.synth.sensing", "SimulatedUser": "collect.synth.users", "sample_users": "collect.synth.users",
    "FAMILIES": "collect.synth.styles", "CONTEXT_FAMILIES": "collect.synth.styles", "ALL_FAMILIES": "collect.synth.styles",
    "Message": "collect.recording", "Recording": "collect.recording", "RecordingError": "collect.recording",
    "RecordingWriter": "collect.recording", "open_recording": "collect.recording",
    "joint_state_message": "collect.messages", "topics": "collect.topics", "triangulate": "collect.triangulation",
    "frame_view": "collect.viewer",
    "CueScheduler": "collect.cue_display", "ScheduledCue": "collect.cue_display", "CueDisplay": "collect.cue_display",
    "simulated_rig": "collect.synth.live_rig", "SimulatedRig": "collect.synth.live_rig",
    "LiveUser": "collect.synth.live_rig",
    "PairResult": "collect.recorder", "RecorderConfig": "collect.recorder", "record": "collect.recorder",
    "add_rig_options": "collect.cli_rig", "open_rig": "collect.cli_rig", "status_printer": "collect.cli_rig",
    "stop_on_signals": "collect.cli_rig", "health_message": "collect.messages",
    "FoxgloveTap": "collect.foxglove_live", "add_foxglove_options": "collect.foxglove_live",
    "foxglove_from_args": "collect.foxglove_live", "foxglove_server": "collect.foxglove_live",
}
__all__ = sorted(_PUBLIC)
__getattr__ = lazy_getattr(__name__, _PUBLIC)
