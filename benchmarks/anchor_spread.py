"""How much each keypose of a dataset moves, over its episodes, relative to each height of its object's box.

    python benchmarks/anchor_spread.py RUNS/TASK/augmented_dataset/augmented.zarr [...]

Per predicted keypose (keyframe, arm) tied to an object (the store's attrs['action_anchor']), the
standard deviation over the store's episodes of the keypose's height above each anchor BiDP can
measure it from (policy/bidp/modeling_bidp.py ANCHOR_HEIGHTS): the top, middle and bottom of the
object's points' box (2nd and 98th percentiles of the points' heights, as the policy reads them off the
episode's cloud), and, for reference, the table (world z = 0, which no policy sees); plus the
spread across (the box's middle in x and y, the same for every height). object_anchor_point "auto"
picks the height per step from the same statistic, in the policy's frame (whose up is the table's normal).
"""
from __future__ import annotations

import sys

import numpy as np
import zarr

HEIGHTS = ("top", "middle", "bottom", "table")


def spreads(path: str) -> list[dict]:
    z = zarr.open(path, mode="r")
    actions = z["data/action"][:]
    clouds, labels, ends = z["meta/point_cloud"][:], z["meta/point_object"][:], z["meta/episode_ends"][:]
    anchors = np.asarray(z.attrs["action_anchor"])
    objects = z.attrs["objects"]
    starts = np.concatenate([[0], ends[:-1]])
    rows = []
    for k in range(int(z.attrs["keyframe_count"])):
        for i, arm in enumerate("LR"):
            o = int(anchors[k, i])
            if o < 0:
                continue
            pos = actions[starts + k, 7 * i:7 * i + 3]
            ref = {h: [] for h in HEIGHTS}
            for e in range(len(ends)):
                p = clouds[e][labels[e] == o]
                lo, hi = np.percentile(p, 2, axis=0), np.percentile(p, 98, axis=0)
                mid = (lo + hi) / 2
                for h, zh in zip(HEIGHTS, (hi[2], mid[2], lo[2], 0.0)):
                    ref[h].append(np.r_[mid[:2], zh])
            row = {"keyframe": k, "arm": arm, "object": objects[o]}
            for h in HEIGHTS:
                off = pos - np.asarray(ref[h])
                row[h] = float(off[:, 2].std() * 1000)
            row["across"] = float(np.linalg.norm((pos - np.asarray(ref["top"]))[:, :2].std(axis=0)) * 1000)
            rows.append(row)
    return rows


def main(argv: list[str]) -> int:
    for path in argv:
        print(f"\n{path}\n\n| keyframe | arm | object | " + " | ".join(f"{h} mm" for h in HEIGHTS) + " | across mm |")
        print("|---" * (4 + len(HEIGHTS)) + "|")
        for r in spreads(path):
            print(f"| {r['keyframe']} | {r['arm']} | {r['object']} | " + " | ".join(f"{r[h]:.1f}" for h in HEIGHTS)
                  + f" | {r['across']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
