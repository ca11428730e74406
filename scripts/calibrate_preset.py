"""Store a standing frame of real capture as a preset's calibration pose.

Used for rigs whose zero pose is not a standing pose (Bandai Namco, whose bones lie
along local +X). Picks the frame of the clip where the body is most upright and
still (legs straight down, arms hanging, lowest joint speed), unless --frame is given:

    python scripts/calibrate_preset.py dataset-1_bow_normal_001.bvh bandai
"""
from __future__ import annotations

import argparse
import json
from importlib import resources

import numpy as np

from usdinbetween.interchange import quat
from usdinbetween.interchange.bvh import read_bvh
from usdinbetween.interchange.kinematics import clip_fk
from usdinbetween.interchange.rigmap import names as nm


def standing_frame(clip, mapping) -> int:
    _, p = clip_fk(clip)
    up = p[:, mapping["Head"]] - p[:, mapping["Hips"]]
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    score = up[:, 1].copy()
    for s in ("Left", "Right"):
        leg = p[:, mapping[s + "Foot"]] - p[:, mapping[s + "UpLeg"]]
        score += -(leg / np.linalg.norm(leg, axis=-1, keepdims=True))[:, 1]
        arm = p[:, mapping[s + "Hand"]] - p[:, mapping[s + "Arm"]]
        score += -(arm / np.linalg.norm(arm, axis=-1, keepdims=True))[:, 1]
    speed = np.zeros(len(p))
    speed[1:] = np.linalg.norm(p[1:] - p[:-1], axis=-1).mean(-1)
    return int(np.argmax(score - 0.5 * speed))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bvh")
    ap.add_argument("preset")
    ap.add_argument("--frame", type=int)
    a = ap.parse_args()
    clip = read_bvh(a.bvh)
    preset = nm.load_preset(a.preset)
    mapping = nm.match_preset(preset, clip.skeleton.names)
    f = a.frame if a.frame is not None else standing_frame(clip, mapping)
    q = quat.abs_w(clip.rotations[f])
    preset["calibration"] = "pose"
    preset["calibration_source"] = f"{clip.name} frame {f}"
    preset["calibration_pose"] = {n: [round(float(v), 6) for v in q[j]] for j, n in enumerate(clip.skeleton.names)}
    joints = preset.pop("joints")
    preset["joints"] = joints
    path = resources.files("usdinbetween.interchange.rigmap").joinpath(f"presets/{a.preset}.json")
    with open(path, "w") as fh:
        json.dump(preset, fh, indent=2)
        fh.write("\n")
    print(f"{a.preset}: calibration pose from {clip.name} frame {f}")


if __name__ == "__main__":
    main()
