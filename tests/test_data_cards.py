"""Data cards: HF-style front matter with the fields users look for."""

from pathlib import Path

import pytest
import yaml

CARDS = Path(__file__).resolve().parents[1] / "data_cards"


@pytest.mark.parametrize(
    "name, licence",
    [("roadwork", "odc-by"), ("coda_lm", "apache-2.0"), ("synth_road", "apache-2.0")],
)
def test_card_front_matter(name, licence):
    text = (CARDS / f"{name}.md").read_text(encoding="utf-8")
    assert text.startswith("---\n")
    meta = yaml.safe_load(text.split("---\n")[1])
    assert meta["license"] == licence and meta["pretty_name"]
    for section in (
        "## How to",
        "## Fields used" if name != "synth_road" else "## Measured counts",
        "## Known issues",
    ):
        assert section in text, (name, section)
