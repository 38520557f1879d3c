#!/usr/bin/python3
"""Writes the PyTorch reference of one training step's losses, which
tests/dynamicdepth/test_step_parity.cpp checks dynamicdepth::step_losses against.

Run from the repo root with Debian's PyTorch (1.13):
    /usr/bin/python3 tests/reference/gen_step_fixtures.py
It rewrites tests/reference/fixtures/step/*.bin (format: tests/reference/FORMAT.md, version 1).

What a case is: fixed "network outputs" (the sigmoid disparities of D^pr and D_t at four scales,
the poses T_{t->t-1} and T_{t->t+1}, DOMD's I^d and O for both sources, the cost volume's argmin
depth and confidence) and a batch (three frames, S_t, K at four levels, the augmentation flags),
drawn at random; the named loss terms of METHOD.md section 6 (Eq. 5-6, 8-11, S1, automasking,
ManyDepth's consistency term) computed from them here, in float64, written independently of the
C++ code in the style of Monodepth2's and ManyDepth's trainers; and the gradient of the total with
respect to every disparity and pose. Automasking's tie-break noise is left out (the C++ side
passes a noise of 0), so that both sides keep the same pixels.

Inputs are float32 values; the reference runs in float64 from them and is rounded once, so it is
exact to float32 and the C++ test measures only our float32 arithmetic.
"""
import os
import sys

import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from gen_fixtures import encode  # noqa: E402  (the .bin writer of FORMAT.md)

OUT_DIR = os.path.join(HERE, "fixtures", "step")
GENERATOR = "tests/reference/gen_step_fixtures.py"
B, H, W = 2, 32, 48
SCALES = 4
FX, CX, FY, CY = 0.58, 0.5, 1.92, 0.5  # normalised intrinsics (KITTI's, as the data sets use)


def f32(t):
    return t.to(torch.float32).to(torch.float64)


# ---- what the C++ config's keys mean here ----

DEFAULTS = dict(min_depth=0.1, max_depth=100.0, ssim_weight=0.85, smoothness_weight=1e-3,
                loss_switching=True, loss_masking=True, manydepth_consistency=True,
                cycle_consistency=True, consistency_on_dynamic=False, multi_reprojection="all",
                off_image_masking=False, photometric_scales="full_resolution", domd=True,
                matching_mask="method")


# ---- geometry (Monodepth2's BackprojectDepth / Project3D) ----

def intrinsics(level):
    w, h = W >> level, H >> level
    K = torch.eye(4, dtype=torch.float64)
    K[0, 0], K[0, 2], K[1, 1], K[1, 2] = FX * w, CX * w, FY * h, CY * h
    K = f32(K)
    return K.expand(B, 4, 4).clone(), f32(torch.inverse(K)).expand(B, 4, 4).clone()


def backproject(depth, inv_K):
    b, _, h, w = depth.shape
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64),
                            torch.arange(w, dtype=torch.float64), indexing="ij")
    pix = torch.stack([xs.reshape(-1), ys.reshape(-1), torch.ones(h * w, dtype=torch.float64)])
    cam = (inv_K[:, :3, :3] @ pix) * depth.reshape(b, 1, -1)
    return torch.cat([cam, torch.ones(b, 1, h * w, dtype=torch.float64)], 1)


def project(points, K, T, h, w):
    P = (K @ T)[:, :3, :]
    cam = P @ points
    pix = cam[:, :2] / (cam[:, 2:3] + 1e-7)
    pix = pix.reshape(-1, 2, h, w).permute(0, 2, 3, 1)
    scale = torch.tensor([2.0 / (w - 1), 2.0 / (h - 1)], dtype=torch.float64)
    return pix * scale - 1.0


def warp(source, occlusion, depth, T, K, inv_K):
    """The source sampled at the target's projection (border padding, align_corners=True), the
    target pixels that land on O (> 0.5) and the grid."""
    h, w = depth.shape[2:]
    grid = project(backproject(depth, inv_K), K, T, h, w)
    image = F.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=True)
    if occlusion is None:
        occluded = torch.zeros_like(depth)
    else:
        o = F.grid_sample(occlusion, grid.detach(), mode="bilinear", padding_mode="border",
                          align_corners=True)
        occluded = (o > 0.5).double()
    return image, occluded, grid.detach()


def off_image(grid):
    h, w = grid.shape[1:3]
    off = (grid[..., 0].abs() > 1 + 1.0 / (w - 1)) | (grid[..., 1].abs() > 1 + 1.0 / (h - 1))
    return off.double().unsqueeze(1)


def disp_to_depth(disp, lo, hi):
    return 1.0 / (1.0 / hi + (1.0 / lo - 1.0 / hi) * disp)


def full_resolution_depth(disp, h, w, lo, hi):
    if disp.shape[2:] != (h, w):
        disp = F.interpolate(disp, [h, w], mode="bilinear", align_corners=False)
    return disp_to_depth(disp, lo, hi)


def at_scale(image, s):
    if s == 0:
        return image
    return F.interpolate(image, [image.shape[2] >> s, image.shape[3] >> s], mode="bilinear",
                         align_corners=False)


# ---- losses (METHOD.md section 6) ----

def ssim(x, y):
    """Monodepth2's SSIM module: clamp((1 - SSIM) / 2, 0, 1) per pixel and channel."""
    C1, C2 = 0.01 ** 2, 0.03 ** 2
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x ** 2
    sigma_y = F.avg_pool2d(y * y, 3, 1) - mu_y ** 2
    sigma_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    n = (2 * mu_x * mu_y + C1) * (2 * sigma_xy + C2)
    d = (mu_x ** 2 + mu_y ** 2 + C1) * (sigma_x + sigma_y + C2)
    return torch.clamp((1 - n / d) / 2, 0, 1)


def photometric(pred, target, gamma):  # Eq. 8
    l1 = (target - pred).abs().mean(1, True)
    return gamma * ssim(pred, target).mean(1, True) + (1 - gamma) * l1


def automasked(reprojection, identity):
    """Monodepth2's min reprojection with ManyDepth's automask (reprojection first, so a tie
    keeps the pixel) and masked mean."""
    r = torch.cat(reprojection, 1).min(1, True)[0]
    if identity is None:
        kept = torch.ones_like(r)
    else:
        i = torch.cat(identity, 1).min(1, True)[0].detach()
        kept = (r.detach() <= i).double()
    return (r * kept).sum() / (kept.sum() + 1e-7), r, kept


def switched(eo_prev, occ_prev, eo_next, occ_next, mask=None):  # Eq. S1
    vis_prev, vis_next = 1 - occ_prev, 1 - occ_next
    both = vis_prev * vis_next
    either = torch.maximum(vis_prev, vis_next)
    e = both * torch.minimum(eo_prev, eo_next) + (1 - both) * (vis_prev * eo_prev +
                                                               (1 - vis_prev) * vis_next * eo_next)
    counted = either if mask is None else either * mask
    return (e * counted).sum() / max(counted.sum().item(), 1.0)


def smoothness(disp, image):  # Eq. 10, Monodepth2's get_smooth_loss on mean-normalised disparity
    d = disp / (disp.mean(2, True).mean(3, True) + 1e-7)
    gx = (d[:, :, :, :-1] - d[:, :, :, 1:]).abs()
    gy = (d[:, :, :-1, :] - d[:, :, 1:, :]).abs()
    ix = (image[:, :, :, :-1] - image[:, :, :, 1:]).abs().mean(1, True)
    iy = (image[:, :, :-1, :] - image[:, :, 1:, :]).abs().mean(1, True)
    return (gx * torch.exp(-ix)).mean() + (gy * torch.exp(-iy)).mean()


def cycle(depth_mf, depth_prior, region_mask):  # Eq. 5-6: D_t supervises D^pr
    a, b = depth_mf.detach(), depth_prior.detach()
    A = ((a - b).abs() / torch.minimum(a, b) > 1).double()
    region = A * region_mask
    return ((depth_mf.detach() - depth_prior).abs() * region).sum() / max(region.sum().item(), 1.0)


def consistency_mask(cv_depth, prior, confidence):  # ManyDepth's compute_matching_mask
    ok = (((cv_depth - prior) / prior) < 1) & (((prior - cv_depth) / cv_depth) < 1)
    return ok.double() * confidence


def step_losses(c, x):
    """The named terms and the total of one joint training step, as METHOD.md section 6 gives
    them; x holds the batch and the network outputs (disparities and poses require grad)."""
    lo, hi, gamma = c["min_depth"], c["max_depth"], c["ssim_weight"]
    per_scale = c["photometric_scales"] == "per_scale"
    I_prev, I_t, I_next, S_t = x["I_prev"], x["I_t"], x["I_next"], x["S_t"]
    K = [x[f"K{s}"] for s in range(SCALES)]
    inv_K = [x[f"inv_K{s}"] for s in range(SCALES)]
    augmented = torch.maximum(x["static_camera"], x["zero_pose"]).reshape(B, 1, 1, 1)
    not_augmented = 1 - augmented
    depth_prior = [full_resolution_depth(x[f"disp_prior{s}"], H, W, lo, hi) for s in range(SCALES)]

    def min_error(e, grid):  # off_image_masking: an off-image sample loses every minimum
        return e + 1e3 * off_image(grid) if c["off_image_masking"] else e

    def level(s):
        return s if per_scale else 0

    def depth_at(s, disp, full):
        return full if level(s) == 0 else full_resolution_depth(disp, disp.shape[2], disp.shape[3],
                                                                lo, hi)

    terms, prior_scale, multi_scale = {}, [], []
    # The depth prior's own loss on the plain sources.
    for s in range(SCALES):
        lv = level(s)
        target = at_scale(I_t, lv)
        if s == 0 or per_scale:
            identity = [photometric(at_scale(I_prev, lv), target, gamma),
                        photometric(at_scale(I_next, lv), target, gamma)]
        depth = depth_at(s, x[f"disp_prior{s}"], depth_prior[s])
        wp, _, gp = warp(at_scale(I_prev, lv), None, depth, x["T_prev"], K[lv], inv_K[lv])
        wn, _, gn = warp(at_scale(I_next, lv), None, depth, x["T_next"], K[lv], inv_K[lv])
        reproj, _, _ = automasked([min_error(photometric(wp, target, gamma), gp),
                                   min_error(photometric(wn, target, gamma), gn)], identity)
        prior_scale.append((reproj, None, smoothness(x[f"disp_prior{s}"], at_scale(I_t, s))))

    # The multi-frame net's loss on DOMD's sources, the poses detached.
    cv_full = F.interpolate(x["cv_argmin_depth"], scale_factor=4, mode="nearest")
    conf_full = F.interpolate(x["cv_confidence"], scale_factor=4, mode="nearest")
    for s in range(SCALES):
        lv = level(s)
        depth = full_resolution_depth(x[f"disp_multi{s}"], H, W, lo, hi)
        target = at_scale(I_t, lv)
        if not c["loss_switching"] and (s == 0 or per_scale):
            identity = [photometric(at_scale(I_prev, lv), target, gamma),
                        photometric(at_scale(I_next, lv), target, gamma)]
        d = depth_at(s, x[f"disp_multi{s}"], depth)
        occ_p = at_scale(x["O_prev"], lv) if c["domd"] else None
        occ_n = at_scale(x["O_next"], lv) if c["domd"] else None
        wp, op_, gp = warp(at_scale(x["Id_prev"], lv), occ_p, d, x["T_prev"].detach(), K[lv],
                           inv_K[lv])
        wn, on_, gn = warp(at_scale(x["Id_next"], lv), occ_n, d, x["T_next"].detach(), K[lv],
                           inv_K[lv])
        if c["off_image_masking"]:
            op_, on_ = torch.maximum(op_, off_image(gp)), torch.maximum(on_, off_image(gn))
        if c["loss_masking"]:  # Eq. 9: a new black-painted target per source
            eo_p = photometric(wp, target * (1 - op_), gamma)
            eo_n = photometric(wn, target * (1 - on_), gamma)
        else:
            eo_p, eo_n = photometric(wp, target, gamma), photometric(wn, target, gamma)
        reliable = where_reliable = None
        if c["manydepth_consistency"]:
            # ManyDepth's compute_matching_mask judges every scale by the finest D^pr.
            judge = depth_prior[0] if c["matching_mask"] == "manydepth" else depth_prior[s]
            consistent = consistency_mask(cv_full, judge.detach(), conf_full)
            if c["consistency_on_dynamic"]:
                consistent = consistent * (1 - S_t)
            reliable = consistent * not_augmented
            if c["multi_reprojection"] == "reliable":
                where_reliable = reliable
            elif c["multi_reprojection"] == "consistent":
                where_reliable = torch.maximum(consistent, augmented.expand_as(consistent))
        if c["loss_switching"]:
            reproj = switched(eo_p, op_, eo_n, on_, where_reliable)
        else:
            loss, r, kept = automasked([min_error(eo_p, gp), min_error(eo_n, gn)], identity)
            if where_reliable is not None:
                kept = kept * where_reliable
                loss = (r * kept).sum() / (kept.sum() + 1e-7)
            reproj = loss
        consistency = None
        if c["manydepth_consistency"]:
            consistency = ((depth - depth_prior[s].detach()).abs() * (1 - reliable)).mean()
            if s == 0:
                terms["multi/manydepth_consistency"] = consistency
        if c["cycle_consistency"]:
            l_c = cycle(depth, depth_prior[s], S_t * not_augmented)
            if s == 0:
                terms["multi/cycle"] = l_c
            consistency = l_c if consistency is None else consistency + l_c
        multi_scale.append((reproj, consistency, smoothness(x[f"disp_multi{s}"], at_scale(I_t, s))))

    def total(scales):  # Eq. 11
        t = 0
        for s, (reproj, consistency, smooth) in enumerate(scales):
            t = t + reproj + (0 if consistency is None else consistency)
            t = t + c["smoothness_weight"] / 2 ** s * smooth
        return t / len(scales)

    for net, scales in (("multi", multi_scale), ("prior", prior_scale)):
        reproj, consistency, smooth = scales[0]
        terms[f"{net}/reprojection"] = reproj
        if consistency is not None:
            terms[f"{net}/consistency"] = consistency
        terms[f"{net}/smoothness"] = smooth
        terms[f"{net}/total"] = total(scales)
        for s in range(1, SCALES):
            reproj, consistency, smooth = scales[s]
            terms[f"{net}/reprojection (scale {s})"] = reproj
            if consistency is not None:
                terms[f"{net}/consistency (scale {s})"] = consistency
            terms[f"{net}/smoothness (scale {s})"] = smooth
    terms["total"] = terms["multi/total"] + terms["prior/total"]
    return terms


# ---- the random inputs ----

def smooth_image(gen, *shape):
    """Float32-exact values in [0, 1]: a coarse random field upsampled, plus fine noise, so that
    SSIM windows see structure and the warps' gradients are not pure noise."""
    coarse = torch.rand(shape[0], shape[1], shape[2] // 4, shape[3] // 4, generator=gen,
                        dtype=torch.float64)
    up = F.interpolate(coarse, list(shape[2:]), mode="bilinear", align_corners=False)
    noise = torch.rand(*shape, generator=gen, dtype=torch.float64)
    return f32((0.8 * up + 0.2 * noise).clamp(0, 1))


def box(gen, shape, frac=0.4):
    """A 0/1 map [B, 1, h, w] with one random axis-aligned box per sample."""
    m = torch.zeros(shape, dtype=torch.float64)
    h, w = shape[2], shape[3]
    for b in range(shape[0]):
        bh, bw = max(2, int(h * frac)), max(2, int(w * frac))
        y = int(torch.randint(0, h - bh, (1,), generator=gen))
        x0 = int(torch.randint(0, w - bw, (1,), generator=gen))
        m[b, 0, y:y + bh, x0:x0 + bw] = 1
    return m


def pose(gen, forward):
    """A small rigid motion [B, 4, 4] (Rodrigues), float32-exact."""
    T = torch.eye(4, dtype=torch.float64).repeat(B, 1, 1)
    for b in range(B):
        r = (torch.rand(3, generator=gen, dtype=torch.float64) - 0.5) * 0.04
        angle = r.norm()
        k = r / angle
        Kx = torch.tensor([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]],
                          dtype=torch.float64)
        T[b, :3, :3] = torch.eye(3, dtype=torch.float64) + torch.sin(angle) * Kx + \
            (1 - torch.cos(angle)) * Kx @ Kx
        t = (torch.rand(3, generator=gen, dtype=torch.float64) - 0.5) * 0.02
        t[2] += forward
        T[b, :3, 3] = t
    return f32(T)


def inputs(seed):
    gen = torch.Generator().manual_seed(seed)
    x = {}
    x["I_prev"], x["I_t"], x["I_next"] = (smooth_image(gen, B, 3, H, W) for _ in range(3))
    x["S_t"] = box(gen, (B, 1, H, W))
    for s in range(SCALES):
        x[f"K{s}"], x[f"inv_K{s}"] = intrinsics(s)
    x["static_camera"] = torch.tensor([0.0, 1.0], dtype=torch.float64)  # sample 1 augmented
    x["zero_pose"] = torch.tensor([0.0, 0.0], dtype=torch.float64)
    for net in ("prior", "multi"):
        for s in range(SCALES):
            x[f"disp_{net}{s}"] = f32(0.05 + 0.55 * torch.rand(B, 1, H >> s, W >> s, generator=gen,
                                                              dtype=torch.float64))
    x["T_prev"], x["T_next"] = pose(gen, 0.03), pose(gen, -0.03)
    # DOMD's sources: the frames with a patch painted in (V) and a box blacked out (O).
    for src in ("prev", "next"):
        painted = x[f"I_{src}"].clone()
        V = box(gen, (B, 1, H, W), 0.3)
        O = box(gen, (B, 1, H, W), 0.3) * (1 - V)
        painted = painted * (1 - V) + V * smooth_image(gen, B, 3, H, W)
        x[f"Id_{src}"] = f32(painted * (1 - O))
        x[f"O_{src}"] = O
    x["cv_argmin_depth"] = f32(0.2 + 2.0 * torch.rand(B, 1, H // 4, W // 4, generator=gen,
                                                     dtype=torch.float64))
    x["cv_confidence"] = (torch.rand(B, 1, H // 4, W // 4, generator=gen) < 0.8).double()
    return x


GRADS = [f"disp_{net}{s}" for net in ("prior", "multi") for s in range(SCALES)] + \
    ["T_prev", "T_next"]

CASES = {
    "default": {},
    "ablations": dict(loss_switching=False, loss_masking=False, multi_reprojection="reliable",
                      off_image_masking=True),
    "per_scale": dict(photometric_scales="per_scale", consistency_on_dynamic=True),
    "consistent": dict(multi_reprojection="consistent", cycle_consistency=False),
    "manydepth_mask": dict(matching_mask="manydepth"),
}


def run_case(name, overrides, seed):
    c = dict(DEFAULTS, **overrides)
    x = inputs(seed)
    for g in GRADS:
        x[g].requires_grad_(True)
    terms = step_losses(c, x)
    terms["total"].backward()
    tensors = {k: v.detach() for k, v in x.items()}
    for k, v in terms.items():
        tensors["term:" + k] = v.detach().reshape(())
    for g in GRADS:
        tensors["grad_" + g] = x[g].grad
    meta = dict(op="step_losses", case="step_losses-" + name,
                params={k: (v if isinstance(v, str) else str(v).lower() if isinstance(v, bool)
                            else repr(v)) for k, v in overrides.items()},
                inputs=[k for k in x], grads=GRADS, outputs=["term:" + k for k in terms],
                int_outputs=[], seed=seed, generator=GENERATOR, torch=torch.__version__)
    return meta, tensors


def main():
    torch.set_num_threads(1)
    os.makedirs(OUT_DIR, exist_ok=True)
    for f in os.listdir(OUT_DIR):
        if f.endswith(".bin"):
            os.remove(os.path.join(OUT_DIR, f))
    total = 0
    for i, (name, overrides) in enumerate(CASES.items()):
        meta, tensors = run_case(name, overrides, 1000 + i)
        data = encode(meta, tensors)
        with open(os.path.join(OUT_DIR, f"step_losses-{name}.bin"), "wb") as f:
            f.write(data)
        total += len(data)
        print(f"step_losses-{name}: total {tensors['term:total'].item():.6f}, {len(data)} bytes")
    print(f"gen_step_fixtures: {total} bytes in {OUT_DIR}")


if __name__ == "__main__":
    main()
