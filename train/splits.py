"""Train/test split rules of the benchmark, selected by name.

- ``"lafan1"``: the official LaFAN1 split. Files are named ``<theme><take>_subjectN.bvh``;
  subjects 1-4 are the training set, subject 5 the test set.
- ``"bandai"``: the Bandai Namco split of ``shared/data/bandai-namco/README.md``. Files are
  named ``dataset-N_<content>_<style>_<id>.bvh`` (content and style may contain dashes,
  never underscores); the test set is every dataset-2 file with style ``youthful`` and every
  dataset-1 file with style ``normal``, the training set is every other file.

- ``"cmu"``: the CMU split of ``shared/data/cmu/README.md``. Files are named ``SS_TT.bvh``
  (subject, take); the test set (``cmu-test``) is subjects 6, 9, 12 and 14, the training set
  (``cmu-train``) subjects 1, 2, 3, 5, 7, 8, 10, 11 and 13.
- ``"folder"``: every file of the folder is a test file (a user's own clips); the benchmark
  takes the L2P statistics from a named training split (``--stats-split``, ``--stats-data``).
- ``"folder-train"``: every file of the folder is a training file (a user's own clips to
  train or fine-tune on, whatever their names; benchmark on other clips with ``"folder"``).
- ``"bandai+cmu"``: both data sets in one folder tree; each file follows the rule whose naming
  it matches (Bandai train + ``cmu-train`` for training; the test part holds both test sets).

Files whose names do not follow the split's naming are left out of both parts (and counted).
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from usdinbetween.interchange.errors import InputError

PARTS = ("train", "test")

_LAFAN1 = re.compile(r"^(?P<seq>.+)_subject(?P<subject>\d+)$", re.I)
_BANDAI = re.compile(r"^dataset-(?P<dataset>\d+)_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<id>\d+)$", re.I)


def _lafan1_part(stem: str) -> str | None:
    m = _LAFAN1.match(stem)
    if not m:
        return None
    s = int(m.group("subject"))
    if 1 <= s <= 4:
        return "train"
    if s == 5:
        return "test"
    return None


def _bandai_part(stem: str) -> str | None:
    m = _BANDAI.match(stem)
    if not m:
        return None
    dataset, style = int(m.group("dataset")), m.group("style").lower()
    if (dataset == 2 and style == "youthful") or (dataset == 1 and style == "normal"):
        return "test"
    return "train"


_CMU = re.compile(r"^(?P<subject>\d{2,3})_(?P<take>\d{2,3})$")
CMU_TEST_SUBJECTS = (6, 9, 12, 14)
CMU_TRAIN_SUBJECTS = (1, 2, 3, 5, 7, 8, 10, 11, 13)


def _cmu_part(stem: str) -> str | None:
    m = _CMU.match(stem)
    if not m:
        return None
    s = int(m.group("subject"))
    if s in CMU_TEST_SUBJECTS:
        return "test"
    if s in CMU_TRAIN_SUBJECTS:
        return "train"
    return None


def _bandai_cmu_part(stem: str) -> str | None:
    return _bandai_part(stem) or _cmu_part(stem)


def _folder_part(stem: str) -> str:
    return "test"


def _folder_train_part(stem: str) -> str:
    return "train"


# "folder": every file is a test file (a user's own clips; the benchmark takes its L2P
# statistics from another, named training split)
SPLITS = {"lafan1": _lafan1_part, "bandai": _bandai_part, "cmu": _cmu_part, "bandai+cmu": _bandai_cmu_part,
          "folder": _folder_part, "folder-train": _folder_train_part}

# Window length and stride of each part (official LaFAN1 extraction).
WINDOWS = {"train": (50, 20), "test": (65, 40)}


def check_split(split: str) -> None:
    if split not in SPLITS:
        raise InputError(f"unknown split {split!r}; choose one of {', '.join(sorted(SPLITS))}")


def check_part(part: str) -> None:
    if part not in PARTS:
        raise InputError(f"unknown part {part!r}; choose 'train' or 'test'")


def classify(path, split: str) -> str | None:
    """``"train"``, ``"test"`` or None (the name does not follow the split's naming)."""
    check_split(split)
    return SPLITS[split](Path(path).stem)


def find_bvh(data_dir) -> list[Path]:
    """Every ``*.bvh`` under ``data_dir`` (recursive), sorted; InputError when none."""
    root = Path(data_dir)
    if not root.exists():
        raise InputError(f"{root}: no such folder")
    if not root.is_dir():
        raise InputError(f"{root}: not a folder (give the folder that holds the BVH files)")
    files, seen = [], set()
    for d, subdirs, names in os.walk(root, followlinks=True):   # symlinked data sets count too
        real = os.path.realpath(d)
        if real in seen:                                        # a link cycle: do not walk it twice
            subdirs[:] = []
            continue
        seen.add(real)
        files += [Path(d) / n for n in names if n.lower().endswith(".bvh") and (Path(d) / n).is_file()]
    files.sort()
    if not files:
        raise InputError(f"{root}: no .bvh files in this folder or its subfolders")
    return files


def split_files(data_dir, split: str, part: str) -> list[Path]:
    """The BVH files of one part of a split, sorted. InputError when the folder is empty
    or the split selects no file."""
    check_split(split)
    check_part(part)
    files = find_bvh(data_dir)
    chosen = [f for f in files if classify(f, split) == part]
    if not chosen:
        unknown = sum(classify(f, split) is None for f in files)
        hint = {"lafan1": "<theme><take>_subjectN.bvh, subjects 1-4 train, 5 test",
                "bandai": "dataset-N_<content>_<style>_<id>.bvh; test = dataset-2 'youthful' and dataset-1 'normal'",
                "cmu": "SS_TT.bvh (subject_take); test = subjects 6, 9, 12, 14; train = 1, 2, 3, 5, 7, 8, 10, 11, 13",
                "bandai+cmu": "the Bandai or the CMU naming",
                "folder": "every file is a test file; statistics come from --stats-split",
                "folder-train": "every file is a training file: benchmark other clips with --split folder"}[split]
        raise InputError(
            f"{data_dir}: split {split!r} selects no {part} file among {len(files)} BVH files "
            f"({unknown} do not follow its naming: {hint})")
    return chosen
