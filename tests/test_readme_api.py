"""The README's Python API block runs as written on the shipped sample and gives the
command line's fill to 1e-3 cm (it carries the fill back with onto_rig, as the command line
does; the root-motion and IK-bone parts of that are tested in test_rootmotion.py)."""
import re
import shutil
from pathlib import Path

import numpy as np

from usdinbetween.interchange import formats
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.runtime.cli import main

REPO = Path(__file__).resolve().parents[1]


def test_the_python_api_block_runs_and_matches_the_command_line(tmp_path, monkeypatch):
    text = (REPO / "README.md").read_text()
    section = text[text.index("## Python API"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    shutil.copy(REPO / "samples" / "stage.usda", tmp_path / "stage.usda")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README Python API", "exec"), {})
    assert main(["stage.usda", "-o", "cli.usda"]) == 0
    _, api = clip_fk(formats.read_clip("stage.inbetween.usda"))
    _, cli = clip_fk(formats.read_clip("cli.usda"))
    assert np.abs(api - cli).max() < 1e-3
