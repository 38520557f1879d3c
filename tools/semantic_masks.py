#!/usr/bin/python3
"""Dynamic-object masks of one synthetic sequence in the layout `ddepth infer --masks` reads, so
that inference on rendered frames runs DOMD (README, "The command line").

usage: /usr/bin/python3 tools/semantic_masks.py data/synth/seq_039 OUT_DIR
then:  build/tools/ddepth infer --checkpoint CK --folder data/synth/seq_039/rgb --masks OUT_DIR

For every frame it writes OUT_DIR/NNNNNN.png (8-bit): 255 where semantic/NNNNNN.png holds one of
the set's dynamic label ids (manifest.json's `dynamic_label_ids`: person, rider, car, truck, bus,
... bicycle), 0 elsewhere. Needs numpy and PIL (Debian's python3-numpy, python3-pil).
"""
import json
import os
import sys

import numpy as np
from PIL import Image


def main(seq_dir, out):
    manifest = os.path.join(os.path.dirname(os.path.abspath(seq_dir)), "manifest.json")
    if not os.path.isfile(manifest):
        sys.exit(f"{manifest}: not found (expected a sequence folder of a synthetic set)")
    with open(manifest) as f:
        dynamic_ids = json.load(f)["dynamic_label_ids"]
    semantic = os.path.join(seq_dir, "semantic")
    names = sorted(os.listdir(semantic))
    os.makedirs(out, exist_ok=True)
    dynamic_px = total_px = 0
    for name in names:
        labels = np.array(Image.open(os.path.join(semantic, name)))
        mask = np.isin(labels, dynamic_ids)
        dynamic_px += int(mask.sum())
        total_px += mask.size
        Image.fromarray(mask.astype(np.uint8) * 255).save(os.path.join(out, name))
    print(f"{len(names)} masks in {out}: {dynamic_px / max(total_px, 1):.3f} of the pixels dynamic")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
