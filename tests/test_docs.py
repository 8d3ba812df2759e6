"""The docs describe the product: docs/model.md gives every default a reason, and nothing points outside the repo."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _table_fields(text: str) -> set[str]:
    """Field names in the first column of docs/model.md's "Defaults and why" table (with or without a prefix)."""
    section = text.split("## Defaults and why", 1)[1].split("\n## ", 1)[0]
    names = set()
    for row in re.findall(r"^\| `([^`]+)` \| [^|]+ \| ([^|]+) \|$", section, re.M):
        if row[1].strip():
            names.add(row[0].split(".")[-1])
    return names


def test_model_md_is_short_and_gives_every_recipe_field_a_reason():
    from cchp.model import CCHPConfig, LSTMConfig
    from cchp.training import SamplerConfig, TrainConfig

    text = (ROOT / "docs" / "model.md").read_text()
    assert len(text.splitlines()) < 300
    listed = _table_fields(text)
    for cls in (TrainConfig, SamplerConfig, CCHPConfig, LSTMConfig):
        missing = [f.name for f in dataclasses.fields(cls) if f.name not in listed]
        assert not missing, f"docs/model.md gives no reason for {cls.__name__} {missing}"
    recipes = sorted(p.stem for p in (ROOT / "cchp" / "training" / "recipes").glob("*.json"))
    for name in recipes:
        assert f"| `{name}` |" in text, f"recipe {name} is not described in docs/model.md"
    assert "(0.70\nof MC" in text or "0.70 of MC" in text  # the decision on Table I's New-user cell is recorded


def test_nothing_points_outside_the_repository():
    files = [ROOT / "README.md", ROOT / "pyproject.toml", *(ROOT / "docs").glob("*.md")]
    files += [p for pkg in ("collect", "annotate", "quality", "cchp") for p in (ROOT / pkg).rglob("*.py")]
    for path in files:
        text = path.read_text()
        assert "../shared" not in text and "DESIGN.md" not in text, path
    for md in [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]:
        for target in re.findall(r"\]\(([^)#]+)", md.read_text()):
            if not target.startswith("http"):
                assert (md.parent / target).exists(), f"{md.name} links {target}, which does not exist"
