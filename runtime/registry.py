"""The shipped models, by name. ``runtime/models/index.json`` (package data) names each
shipped ONNX file with its training data, license and one benchmark line, and which one is
the default; ``--model NAME`` and ``Stepper(NAME)`` take a name as well as a path."""
from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources
from pathlib import Path

from usdinbetween.interchange.errors import ModelError

INDEX = "models/index.json"


def models_dir() -> Path:
    return Path(str(resources.files("usdinbetween.runtime").joinpath("models")))


@lru_cache(maxsize=None)
def index() -> dict:
    """``{"default": NAME, "models": {NAME: {"file", "data", "license", "benchmark", ...}}}``."""
    p = models_dir() / "index.json"
    if not p.is_file():
        return {"default": "default", "models": {"default": {"file": "default.onnx"}}}
    return json.loads(p.read_text())


def names() -> list[str]:
    return list(index()["models"])


def default_name() -> str:
    return index()["default"]


def resolve(model=None) -> Path:
    """The ONNX file of a shipped model's name (None: the default), or ``model`` itself as a
    path. A name that is neither a shipped model nor an existing file is refused with the
    list of names."""
    if model is None:
        model = default_name()
    s = str(model)
    entry = index()["models"].get(s)
    if entry is not None:
        path = models_dir() / entry["file"]
        if not path.is_file():
            raise ModelError(f"the shipped model {s!r} is not installed ({path} does not exist); "
                             "pass --model FILE.onnx (see runtime/models/README.md for how to get one)")
        return path
    path = Path(s)
    if path.is_file():
        return path
    if path.suffix.lower() != ".onnx" and "/" not in s and "\\" not in s:
        raise ModelError(f"no shipped model is named {s!r}; the shipped models are {', '.join(names())} "
                         "(`usdinbetween models` lists them), or pass a path to an .onnx file")
    raise ModelError(f"{path}: no such model file; pass a shipped model's name ({', '.join(names())}) "
                     "or a path to an .onnx file")
