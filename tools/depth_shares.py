#!/usr/bin/python3
"""What share of a synthetic split's ground truth lies nearer or farther than given depths?

usage: /usr/bin/python3 tools/depth_shares.py data/synth NEAR_M FAR_M [SPLIT]

Over the target frames of the split's evaluation samples (every frame that has a previous one, as
`ddepth eval` reads them) it pools the valid ground-truth pixels, depth in (1e-3, 80] m as the
evaluation keeps them, and prints the share nearer than NEAR_M and the share beyond FAR_M.
docs/METHOD_NOTES.md ("The cost volume's nearest hypothesis lies behind the near pixels") uses it
for the pixels outside a model's hypotheses: NEAR_M and FAR_M are min_depth_bin and max_depth_bin
times the model's pose scale |t_gt| / |t_pred|. Needs numpy and PIL (python3-numpy, python3-pil).
"""
import glob
import json
import sys

import numpy as np
from PIL import Image


def main():
    if len(sys.argv) not in (4, 5):
        sys.exit(__doc__)
    root, near, far = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    split = sys.argv[4] if len(sys.argv) == 5 else "test"
    with open(f"{root}/manifest.json") as f:
        manifest = json.load(f)
    if split not in manifest["split"]:
        sys.exit(f"{root}/manifest.json: no split '{split}' (it has {', '.join(manifest['split'])})")
    scale = float(manifest["depth_scale"])
    depths = []
    for seq in manifest["split"][split]:
        files = sorted(glob.glob(f"{root}/{seq}/depth/*.png"))
        if not files:
            sys.exit(f"{root}/{seq}/depth: no depth PNGs")
        for path in files[1:]:  # frame 0 has no previous frame
            d = np.asarray(Image.open(path), dtype=np.float64) / scale
            depths.append(d[(d > 1e-3) & (d <= 80)])
    v = np.concatenate(depths)
    print(f"{split}: {len(depths)} frames, {v.size} valid pixels")
    print(f"nearer than {near:g} m: {np.mean(v < near):.4f}")
    print(f"beyond {far:g} m: {np.mean(v > far):.4f}")


if __name__ == "__main__":
    main()
