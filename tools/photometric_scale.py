#!/usr/bin/python3
"""Does a synthetic set's own ground truth explain its frames best at the true scale?

usage: /usr/bin/python3 tools/photometric_scale.py data/synth [WIDTH HEIGHT]

For a few frames t of a few sequences it warps I_{t-1} into t with the true depth of t, the true
pose T_{t->t-1} (poses.txt) and K (intrinsics.json), the translation multiplied by s, and prints the
mean L1 photometric error over the static pixels (semantic classes not dynamic, with depth, landing
inside the image) for each s. With consistent data the least error is at s = 1. Frames are used at
their rendered size, or resized to WIDTH x HEIGHT (bilinear; depth and labels nearest) with K
scaled from its normalised form, as the loaders do. docs/METHOD_NOTES.md ("The pose net against the
true poses") compares this with the depth-to-pose scale of trained models. Needs numpy, PIL and
torch (Debian's python3-numpy, python3-pil, python3-torch).
"""
import json
import sys

import numpy as np
import torch
import torch.nn.functional as F
from PIL import Image

DYNAMIC_LABEL_IDS = [24, 25, 26, 27, 28, 29, 30, 32, 33]  # Cityscapes label ids, as the renderer's
SCALES = [0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2]
SEQUENCES = ["seq_000", "seq_005", "seq_010", "seq_020", "seq_033"]
FRAMES = [10, 30, 50]


def read(root, seq, kind, i, size, resample):
    im = Image.open(f"{root}/{seq}/{kind}/{i:06d}.png")
    return np.array(im if size is None else im.resize(size, resample))


def errors(root, seq, t, size):
    poses = np.loadtxt(f"{root}/{seq}/poses.txt").reshape(-1, 3, 4)
    cam_to_world = [np.vstack([p, [0, 0, 0, 1]]) for p in poses]
    with open(f"{root}/{seq}/intrinsics.json") as f:
        intr = json.load(f)
    W, H = size if size is not None else (intr["width"], intr["height"])
    K = np.array([[intr["fx"] * W, 0, intr["cx"] * W], [0, intr["fy"] * H, intr["cy"] * H],
                  [0, 0, 1]])
    image = lambda i: torch.tensor(read(root, seq, "rgb", i, size, Image.BILINEAR) / 255.0
                                   ).permute(2, 0, 1)[None].float()
    I_t, I_prev = image(t), image(t - 1)
    depth = read(root, seq, "depth", t, size, Image.NEAREST).astype(np.float64) / 256.0
    labels = read(root, seq, "semantic", t, size, Image.NEAREST)
    T = np.linalg.inv(cam_to_world[t - 1]) @ cam_to_world[t]  # T_{t -> t-1}
    v, u = np.mgrid[0:H, 0:W]
    pixels = np.stack([u, v, np.ones_like(u)], 0).reshape(3, -1).astype(np.float64)
    X = (np.linalg.inv(K) @ pixels) * depth.reshape(1, -1)
    static = (depth.reshape(-1) > 0) & ~np.isin(labels.reshape(-1), DYNAMIC_LABEL_IDS)
    out = []
    for s in SCALES:
        p = K @ (T[:3, :3] @ X + s * T[:3, 3:4])
        gx = 2 * (p[0] / (p[2] + 1e-7)) / (W - 1) - 1
        gy = 2 * (p[1] / (p[2] + 1e-7)) / (H - 1) - 1
        grid = torch.tensor(np.stack([gx, gy], -1).reshape(1, H, W, 2)).float()
        warped = F.grid_sample(I_prev, grid, align_corners=True, padding_mode="border")
        keep = static & (np.abs(gx) < 1) & (np.abs(gy) < 1)
        out.append((warped - I_t).abs().mean(1).reshape(-1).numpy()[keep].mean())
    return out


def main(root, size):
    table = np.array([errors(root, seq, t, size) for seq in SEQUENCES for t in FRAMES])
    where = "rendered size" if size is None else f"{size[0]}x{size[1]}"
    for s, e in zip(SCALES, table.mean(0)):
        print(f"{where}: translation x {s:.2f}  mean L1 {e:.5f}")
    print(f"least error at x {SCALES[int(np.argmin(table.mean(0)))]:.2f}")


if __name__ == "__main__":
    if len(sys.argv) not in (2, 4):
        sys.exit(__doc__)
    main(sys.argv[1], None if len(sys.argv) == 2 else (int(sys.argv[2]), int(sys.argv[3])))
