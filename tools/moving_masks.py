#!/usr/bin/python3
"""Masks S of only the moving instances of a synthetic set, for the experiment of
docs/METHOD_NOTES.md ("The parked cars are not a DOMD problem").

usage: /usr/bin/python3 tools/moving_masks.py data/synth OUT_DIR
then:  build/tools/ddepth train --config configs/demo.json --set mask_dir=OUT_DIR ...

For every frame it writes OUT_DIR/seq_NNN/rgb/NNNNNN.png (the path `mask_dir` looks up for the image
seq_NNN/rgb/NNNNNN.png): 13, the Cityscapes train id of "car" and one of the default mask ids,
where the pixel's instance (instance/NNNNNN.png, 16-bit) is an object of tracks.json with
"moving": true, and 0 elsewhere. Needs numpy and PIL (Debian's python3-numpy, python3-pil).
"""
import json
import os
import sys

import numpy as np
from PIL import Image


def main(root, out):
    instance_px = moving_px = 0
    for seq in sorted(d for d in os.listdir(root) if d.startswith("seq_")):
        with open(os.path.join(root, seq, "tracks.json")) as f:
            tracks = json.load(f)
        moving = [o["instance"] for o in tracks["objects"] if o["moving"]]
        os.makedirs(os.path.join(out, seq, "rgb"), exist_ok=True)
        for name in sorted(os.listdir(os.path.join(root, seq, "instance"))):
            ids = np.array(Image.open(os.path.join(root, seq, "instance", name))).astype(np.int64)
            mask = np.isin(ids, moving)
            instance_px += int((ids > 0).sum())
            moving_px += int(mask.sum())
            Image.fromarray((mask * 13).astype(np.uint8)).save(os.path.join(out, seq, "rgb", name))
    print(f"{moving_px} of {instance_px} instance pixels move ({moving_px / max(instance_px, 1):.3f})")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
