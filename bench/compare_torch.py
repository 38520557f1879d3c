"""Our kernel benchmarks against the same work in PyTorch, timed in one run, as a ratio table.

What it measures: for every Google Benchmark in build/bench/bench_*, named
"<family>/<fwd|fwdbwd>/<shape>" (e.g. conv2d/fwd/N1_C64_H32_W104_O64_k3_s1), the median real time
of our kernel and of the same computation in Debian's PyTorch (1.13, /usr/bin/python3), and
speedup = torch_ms / ours_ms (> 1: ours is faster).
    fwd     forward only (torch: under torch.no_grad()),
    fwdbwd  forward + backward from a fixed random output gradient g made outside the timing, as
            our benchmarks do: out.backward(g), the backward of (out * g).sum() without timing
            the multiply and sum that our side does not do either.
Inputs are as in bench/bench_*.cpp: e.g. grid_sample's grid is warp-like (identity, zoom, shift,
per-pixel noise) since its memory access pattern, not its values, sets the time.

How: one name at a time, ours then torch's, so that both sides of a ratio see the same machine load.
Ours: the binary with --benchmark_repetitions=N --benchmark_report_aggregates_only=true, its
"median" aggregate. Torch: 2 threads (torch.set_num_threads(2); it defaults to 1 here),
ATEN_CPU_CAPABILITY=avx512, or with --isa avx2 torch held to AVX2 (ISA_ENV; read at import: the
script re-executes itself with the variables set), a warm-up,
then N samples, each the mean of enough calls to last --min-time seconds (as Google Benchmark
does with our benchmarks' MinTime(0.3)), and their median.
The header names the BLAS torch loaded: Debian's torch falls back to it for small convolutions, and
with the netlib reference BLAS the comparison would be dishonest (docs/ENGINE.md); OpenBLAS is
expected.

Writes build/bench/compare.json (list of {"name", "ours_ms", "torch_ms", "speedup", ...}) and
build/bench/compare.md (the table with date, machine, threads, torch version and BLAS).

    /usr/bin/python3 bench/compare_torch.py --build build [--filter REGEX] [--repetitions 3]
"""

import argparse
import datetime
import json
import math
import os
import re
import statistics
import subprocess
import sys
import time
from pathlib import Path

TORCH_THREADS = 2
# 2 cores x 2 FMA ports x 16 fp32 lanes x 2 flops x 2.6 GHz (docs/ENGINE.md); half of it with AVX2.
PEAK_GFLOPS = {"avx512": 333.0, "avx2": 166.5}

# --isa: what torch may use, set before it is imported. ATEN_CPU_CAPABILITY picks ATen's own
# kernels; oneDNN (its convolutions) and OpenBLAS detect the CPU themselves and are capped by
# their own variables. avx2 is the comparison for a build without AVX-512 (-DDD_MARCH=x86-64-v3).
ISA_ENV = {
    "avx512": {"ATEN_CPU_CAPABILITY": "avx512"},
    "avx2": {"ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2",
             "OPENBLAS_CORETYPE": "Haswell"},
}

# Which binary holds which families: used only to say what was skipped because it was not built.
BINARY_FAMILIES = {
    "bench_conv": ["conv2d", "conv2d_bf16"],
    "bench_sample": ["grid_sample", "upsample"],
    "bench_norm": ["bn_relu"],
    "bench_ssim": ["ssim"],
    "bench_plane_sweep": ["cost_volume", "cost_volume_fs"],
    "bench_networks": ["encoder", "depthnet", "encoder_bf16", "depthnet_bf16"],
    "bench_optim": ["adam"],
    "bench_peak": ["peak"],
}

# Suffixes Google Benchmark appends to a registered name (UseRealTime(), Iterations(n), ...).
GB_SUFFIX = re.compile(
    r"(/(real_time|manual_time|iterations:\d+|repeats:\d+|threads:\d+|min_time:[\d.]+s?))+$")


def parse_args():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--build", default="build", help="build directory holding bench/bench_*")
    p.add_argument("--filter", default=".", help="regex on benchmark names (Google Benchmark's)")
    p.add_argument("--repetitions", type=int, default=3, help="repetitions per side (median kept)")
    p.add_argument("--min-time", type=float, default=0.3,
                   help="seconds per torch repetition (ours: each benchmark's MinTime, 0.3)")
    p.add_argument("--isa", choices=sorted(ISA_ENV), default="avx512",
                   help="the widest vectors torch may use; avx2 to compare a build without "
                        "AVX-512 (default avx512)")
    return p.parse_args()


def ensure_dispatch(isa):
    """Re-executes this script with the variables of ISA_ENV[isa] unless they are set already
    (torch reads them at import; its default dispatch here is AVX2)."""
    wanted = ISA_ENV[isa]
    if all(os.environ.get(k) == v for k, v in wanted.items()):
        return
    env = dict(os.environ, **wanted)
    os.execve(sys.executable, [sys.executable, os.path.abspath(__file__)] + sys.argv[1:], env)


# --------------------------------------------------------------------------------------------------
# Names and shapes


def parse_name(name):
    """'conv2d/fwd/N1_C64_H32_W104_O64_k3_s1' -> ('conv2d', 'fwd', {'N': 1, 'C': 64, ...}).
    A word without digits becomes dims['kind'] ('nearest', 'cv'); '_to_H128_W416' gives Ho, Wo."""
    family, mode, shape = GB_SUFFIX.sub("", name).split("/", 2)
    head, _, tail = shape.partition("_to_")
    dims = {}
    for token in head.split("_"):
        m = re.fullmatch(r"([A-Za-z]+?)(\d+)", token)
        if m:
            dims[m.group(1)] = int(m.group(2))
        else:
            dims["kind"] = token
    for token in filter(None, tail.split("_")):
        m = re.fullmatch(r"([A-Za-z]+?)(\d+)", token)
        dims[m.group(1) + "o"] = int(m.group(2))
    return family, mode, dims


def conv2d_flops(dims, mode):
    """2*N*Cout*Ho*Wo*Cin*k*k multiply-adds-as-two for the forward; backward (input and weight
    gradients) costs twice that again."""
    n, c, h, w, o, k, s = (dims[key] for key in ("N", "C", "H", "W", "O", "k", "s"))
    pad = dims.get("p", k // 2)  # "_p0": no padding (the disparity head); else "same"
    ho, wo = (h + 2 * pad - k) // s + 1, (w + 2 * pad - k) // s + 1
    forward = 2.0 * n * o * ho * wo * c * k * k
    return forward * (3 if mode == "fwdbwd" else 1)


# --------------------------------------------------------------------------------------------------
# Our side: Google Benchmark binaries


def find_binaries(build):
    bench_dir = Path(build) / "bench"
    return sorted(p for p in bench_dir.glob("bench_*") if p.is_file() and os.access(p, os.X_OK))


def list_benchmarks(binary, regex):
    cmd = [str(binary), "--benchmark_list_tests=true", f"--benchmark_filter={regex}"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    return [line.strip() for line in out.splitlines() if line.strip()]


# The instruction sets our binaries said their kernels use (bench_util.h's context "dd_kernels").
OURS_KERNELS = set()


def run_ours(binary, name, repetitions):
    """Median real time in ms of one benchmark: the 'median' aggregate, or with one repetition (no
    aggregates then) the plain run."""
    cmd = [str(binary), f"--benchmark_filter=^{re.escape(name)}$", "--benchmark_format=json",
           f"--benchmark_repetitions={repetitions}", "--benchmark_report_aggregates_only=true"]
    report = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    OURS_KERNELS.add(report.get("context", {}).get("dd_kernels", "?"))
    to_ms = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}
    runs = [b for b in report["benchmarks"] if b.get("run_name", b["name"]) == name]
    medians = [b for b in runs if b.get("aggregate_name") == "median"]
    chosen = medians or [b for b in runs if b.get("run_type", "iteration") == "iteration"]
    if not chosen:
        raise RuntimeError(f"{binary.name}: no result for {name}")
    return statistics.median(b["real_time"] * to_ms[b["time_unit"]] for b in chosen)


# --------------------------------------------------------------------------------------------------
# Torch side: one case per family, built from the shape in the name. Each returns (forward, leaves):
# forward() computes the output (a tensor or a list of tensors) from the leaf tensors whose
# gradients the fwdbwd benchmark asks for.


def conv2d_case(torch, F, d):
    x = torch.randn(d["N"], d["C"], d["H"], d["W"])
    w = torch.randn(d["O"], d["C"], d["k"], d["k"]) / math.sqrt(d["C"] * d["k"] * d["k"])
    return (lambda: F.conv2d(x, w, None, d["s"], d.get("p", d["k"] // 2))), [x, w]


def conv2d_bf16_case(torch, F, d):
    """conv2d with bfloat16 products on float32 tensors, as ours with ConvPrecision::bf16: the
    operands converted to bfloat16 inside the timed call and the output back to float32 (what
    torch.autocast("cpu", dtype=torch.bfloat16) does around a convolution); the gradients reach
    the float32 leaves through the conversions. oneDNN runs its AVX512-BF16 kernels for it."""
    _, (x, w) = conv2d_case(torch, F, d)
    stride, pad = d["s"], d.get("p", d["k"] // 2)
    return (lambda: F.conv2d(x.bfloat16(), w.bfloat16(), None, stride, pad).float()), [x, w]


def warp_grid(torch, n, h, w):
    """[n, h, w, 2] as bench_sample.cpp's: per image a zoom of up to 5 % and a shift of up to
    0.05, plus per-pixel noise of up to 4 pixels, in align_corners coordinates (a few fall out)."""
    def u(*shape):
        return torch.empty(*shape).uniform_(-1, 1)

    zoom, sx, sy = 1 + 0.05 * u(n, 1, 1), 0.05 * u(n, 1, 1), 0.05 * u(n, 1, 1)
    gx = torch.linspace(-1, 1, w).view(1, 1, w) * zoom + sx + 8 / w * u(n, h, w)
    gy = torch.linspace(-1, 1, h).view(1, h, 1) * zoom + sy + 8 / h * u(n, h, w)
    return torch.stack([gx, gy], dim=-1).contiguous()


def grid_sample_case(torch, F, d):
    def sample(x, grid):
        return F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)

    if d.get("kind") == "cv":
        # Cost-volume form: P grids [1, H, W, 2] over one [1, C, H, W] feature map, a call a plane.
        feat = torch.randn(1, d["C"], d["H"], d["W"])
        grids = [warp_grid(torch, 1, d["H"], d["W"]) for _ in range(d["P"])]
        return (lambda: [sample(feat, g) for g in grids]), [feat] + grids
    x = torch.randn(d["N"], d["C"], d["H"], d["W"])
    grid = warp_grid(torch, d["N"], d["H"], d["W"])
    return (lambda: sample(x, grid)), [x, grid]


def upsample_case(torch, F, d):
    x = torch.randn(d["N"], d["C"], d["H"], d["W"])
    if d["kind"] == "nearest":
        return (lambda: F.interpolate(x, scale_factor=2, mode="nearest")), [x]
    size = (d["Ho"], d["Wo"])
    return (lambda: F.interpolate(x, size=size, mode="bilinear", align_corners=False)), [x]


def ssim_case(torch, F, d):
    """Monodepth2's SSIM (layers.py) written out: reflection pad 1, five 3x3 average pools."""
    pad, pool = torch.nn.ReflectionPad2d(1), torch.nn.AvgPool2d(3, 1)
    c1, c2 = 0.01**2, 0.03**2
    x = torch.rand(d["N"], d["C"], d["H"], d["W"])
    y = torch.rand(d["N"], d["C"], d["H"], d["W"])

    def ssim():
        xp, yp = pad(x), pad(y)
        mu_x, mu_y = pool(xp), pool(yp)
        sigma_x = pool(xp**2) - mu_x**2
        sigma_y = pool(yp**2) - mu_y**2
        sigma_xy = pool(xp * yp) - mu_x * mu_y
        n = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
        dd = (mu_x**2 + mu_y**2 + c1) * (sigma_x + sigma_y + c2)
        return torch.clamp((1 - n / dd) / 2, 0, 1)

    return ssim, [x, y]


def bn_relu_case(torch, F, d):
    """BatchNorm2d in training mode (batch statistics, running stats updated) followed by ReLU."""
    c = d["C"]
    x = torch.randn(d["N"], c, d["H"], d["W"])
    gamma, beta = 1 + 0.1 * torch.randn(c), 0.1 * torch.randn(c)
    running_mean, running_var = torch.zeros(c), torch.ones(c)

    def bn_relu():
        return F.relu(F.batch_norm(x, running_mean, running_var, gamma, beta, training=True))

    return bn_relu, [x, gamma, beta]


def cost_volume_case(torch, F, d, grad_fs=False):
    """ManyDepth's cost volume as a loop over planes (bench_plane_sweep.cpp's fused kernel does the
    same work): per plane grid_sample (zeros, align_corners=True) of the lookup features at a
    warp-like grid, |F_t - warped|, mean over channels; the P planes stacked to [N, P, H, W].
    Gradient to the target features (and with grad_fs to the lookup features too)."""
    ft, fs = torch.randn(d["N"], d["C"], d["H"], d["W"]), torch.randn(d["N"], d["C"], d["H"], d["W"])
    grids = [warp_grid(torch, d["N"], d["H"], d["W"]) for _ in range(d["P"])]

    def volume():
        return torch.stack([(ft - F.grid_sample(fs, g, mode="bilinear", padding_mode="zeros",
                                                align_corners=True)).abs().mean(1)
                            for g in grids], 1)

    return volume, [ft, fs] if grad_fs else [ft]


def network_case(torch, F, d, with_decoder):
    """bench_networks.cpp's work: the ResNet18 encoder (torchvision's modules, Monodepth2's input
    normalisation) alone or with the Monodepth2 depth decoder, in training mode (batch statistics);
    fwdbwd backpropagates into every parameter. The reference modules are the ones the parity
    tests use (tests/reference/nn_reference.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests" / "reference"))
    import nn_reference
    encoder = nn_reference.Encoder(1)
    decoder = nn_reference.DepthDecoder() if with_decoder else None
    encoder.train()
    x = torch.rand(d["N"], 3, d["H"], d["W"])
    params = list(encoder.parameters()) + (list(decoder.parameters()) if decoder else [])

    def forward():
        features = encoder.torchvision_forward(x)  # torchvision's own forward, no hooks
        return decoder(features) if decoder else features

    return forward, params


def autocast_bf16(case):
    """A network case run under torch.autocast("cpu", dtype=torch.bfloat16), PyTorch's mixed
    precision on the CPU (its convolutions in bfloat16, through oneDNN's AVX512-BF16 kernels):
    the counterpart of ours with ConvPrecision::bf16. Backward runs outside the context, as
    PyTorch's documentation asks."""
    def make(torch, F, d):
        forward, leaves = case(torch, F, d)

        def mixed():
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return forward()

        return mixed, leaves

    return make


def adam_case(torch, F, d):
    """torch.optim.Adam's step over one parameter of P floats with a fixed gradient (the defaults:
    no foreach or fused kernel is asked for, as a user's script would not)."""
    p = torch.rand(d["P"]) * 2 - 1
    p.grad = (torch.rand(d["P"]) * 2 - 1) * 1e-3
    opt = torch.optim.Adam([p], lr=1e-4)
    return (lambda: opt.step()), []


TORCH_CASES = {
    "encoder": lambda torch, F, d: network_case(torch, F, d, False),
    "depthnet": lambda torch, F, d: network_case(torch, F, d, True),
    "encoder_bf16": autocast_bf16(lambda torch, F, d: network_case(torch, F, d, False)),
    "depthnet_bf16": autocast_bf16(lambda torch, F, d: network_case(torch, F, d, True)),
    "conv2d": conv2d_case,
    "conv2d_bf16": conv2d_bf16_case,
    "grid_sample": grid_sample_case,
    "upsample": upsample_case,
    "ssim": ssim_case,
    "bn_relu": bn_relu_case,
    "cost_volume": cost_volume_case,
    "cost_volume_fs": lambda torch, F, d: cost_volume_case(torch, F, d, grad_fs=True),
    "adam": adam_case,
}


def as_list(out):
    return out if isinstance(out, (list, tuple)) else [out]


def make_step(torch, forward, leaves, mode):
    """The timed unit: fwd = forward under no_grad; fwdbwd = forward + backward from fixed output
    gradients (one per output when there are several, as the cost volume's 96 planes)."""
    if mode in ("fwd", "step"):  # step: an optimiser's, which runs under no_grad itself
        def step():
            with torch.no_grad():
                forward()
        return step
    for t in leaves:
        t.requires_grad_(True)
    with torch.no_grad():
        seeds = [torch.randn_like(o) for o in as_list(forward())]

    def step():
        for t in leaves:
            t.grad = None
        torch.autograd.backward(as_list(forward()), seeds)
    return step


def time_step(step, repetitions, min_time):
    """Median over repetitions of the mean time of k calls, k chosen so a sample lasts min_time."""
    # Warm-up: torch's allocator, oneDNN's primitive cache, the page faults of first touch.
    start, calls = time.perf_counter(), 0
    while calls < 3 or time.perf_counter() - start < 0.2:
        step()
        calls += 1
    per_call = (time.perf_counter() - start) / calls
    k = max(1, math.ceil(min_time / per_call))
    samples = []
    for _ in range(repetitions):
        t0 = time.perf_counter()
        for _ in range(k):
            step()
        samples.append((time.perf_counter() - t0) / k * 1e3)
    return statistics.median(samples)


def run_torch(torch, F, name, repetitions, min_time):
    family, mode, dims = parse_name(name)
    torch.manual_seed(0)
    forward, leaves = TORCH_CASES[family](torch, F, dims)
    return time_step(make_step(torch, forward, leaves, mode), repetitions, min_time)


# --------------------------------------------------------------------------------------------------
# What was compared against


def torch_blas(torch):
    """The BLAS torch actually loaded (from /proc/self/maps after a matrix multiply), and where
    Debian's libblas.so.3 alternative points."""
    torch.mm(torch.randn(64, 64), torch.randn(64, 64))
    with open("/proc/self/maps") as maps:
        libs = {line.split()[-1] for line in maps if re.search(r"/lib(open)?blas[^/]*\.so", line)}
    if any("openblas" in lib for lib in libs):
        versions = [re.search(r"libopenblas\w*-r([\d.]+)\.so", lib) for lib in libs]
        version = next((m.group(1) for m in versions if m), "?")
        variants = [v for v in ("openmp", "pthread", "serial") if any(v in lib for lib in libs)]
        variant = variants[0] if variants else "?"
        label = f"OpenBLAS {version} ({variant})"
    elif any("/blas/" in lib for lib in libs):
        label = "netlib reference BLAS (slow: install libopenblas0-openmp)"
    else:
        label = "unknown"
    try:
        cmd = ["update-alternatives", "--query", "libblas.so.3-x86_64-linux-gnu"]
        query = subprocess.run(cmd, capture_output=True, text=True).stdout
        alternative = next(line.split(": ", 1)[1] for line in query.splitlines()
                           if line.startswith("Value:"))
    except (OSError, StopIteration):
        alternative = "?"
    return f"{label}; libblas.so.3 -> {alternative}"


def machine_info(torch, blas, isa):
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next(line.split(":", 1)[1].strip() for line in lscpu.splitlines()
                     if line.startswith("Model name"))
    except (OSError, StopIteration):
        model = "?"
    capability = re.search(r"CPU capability usage: (\S+)", torch.__config__.show())
    return {
        "date": datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
        "cpu": f"{model}, {os.cpu_count()} logical CPUs",
        "torch": f"{torch.__version__}, {torch.get_num_threads()} threads, "
                 f"dispatch {capability.group(1) if capability else '?'}",
        "blas": blas,
        "isa": isa,
        "peak": PEAK_GFLOPS[isa],
        "load": load_average(),
    }


def load_average():
    """The 1-minute load average: above ~0.5 other work shares the 2 cores and ratios get noisy."""
    return "%.2f" % os.getloadavg()[0]


# --------------------------------------------------------------------------------------------------
# Output


COLUMNS = [("name", "{}"), ("ours_ms", "{:.3f}"), ("torch_ms", "{:.3f}"), ("speedup", "{:.2f}"),
           ("ours_gflops", "{:.1f}"), ("torch_gflops", "{:.1f}"), ("ours_peak", "{:.0%}"),
           ("torch_peak", "{:.0%}")]


def add_derived(row, peak):
    """speedup, and for conv2d the GFLOP/s of both sides and their fraction of the peak."""
    row["speedup"] = row["torch_ms"] / row["ours_ms"]
    family, mode, dims = parse_name(row["name"])
    if family in ("conv2d", "conv2d_bf16"):
        gflop = conv2d_flops(dims, mode) / 1e9
        for side in ("ours", "torch"):
            row[f"{side}_gflops"] = gflop / (row[f"{side}_ms"] * 1e-3)
            row[f"{side}_peak"] = row[f"{side}_gflops"] / peak
    return row


def table_cells(rows):
    """Header and formatted cells; the GFLOP/s columns only when some row (a conv2d) has them."""
    columns = [(c, fmt) for c, fmt in COLUMNS if any(c in r for r in rows)]
    header = [c for c, _ in columns]
    body = [[fmt.format(r[c]) if c in r else "" for c, fmt in columns] for r in rows]
    return header, body


def print_table(info, rows, skipped):
    print(f"\n{info['date']}  {info['cpu']}  (load average {info['load']})")
    print(f"torch {info['torch']}; BLAS: {info['blas']}")
    print(f"ours: {info['ours']} kernels")
    print(f"torch limited to {info['isa']} ({', '.join(f'{k}={v}' for k, v in ISA_ENV[info['isa']].items())})")
    print(f"speedup = torch_ms / ours_ms; peak = {info['peak']:.0f} GFLOP/s (conv2d only)")
    if float(info["load"].split()[0]) > 0.5:
        print("warning: other work was running (load average above 0.5): the ratios are noisy")
    print()
    header, body = table_cells(rows)
    widths = [max(len(x) for x in col) for col in zip(header, *body)]
    for cells in [header] + body:
        aligned = [cells[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]
        print("  ".join(aligned))
    for line in skipped:
        print("skipped:", line)


def write_markdown(path, info, rows, skipped, repetitions):
    header, body = table_cells(rows)
    lines = [
        "# Kernel benchmarks: ours vs PyTorch",
        "",
        f"- date: {info['date']}",
        f"- machine: {info['cpu']}, load average {info['load']} (1 minute, start and end)",
        f"- torch: {info['torch']}",
        f"- torch's BLAS: {info['blas']}",
        f"- medians of {repetitions} repetitions each side, measured alternately in one run;",
        f"- ours: {info['ours']} kernels (the build's instruction set)",
        f"- torch limited to {info['isa']}: "
        + ", ".join(f"{k}={v}" for k, v in ISA_ENV[info["isa"]].items()),
        f"  speedup = torch_ms / ours_ms (> 1: ours is faster); peak {info['peak']:.0f} GFLOP/s",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "|".join("---" if i == 0 else "---:" for i in range(len(header))) + "|",
    ]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    lines += [""] + [f"Skipped: {s}" for s in skipped]
    path.write_text("\n".join(lines) + "\n")


def write_json(path, rows):
    path.write_text(json.dumps(rows, indent=1) + "\n")


# --------------------------------------------------------------------------------------------------


def missing_binaries(build, binaries):
    present = {b.name for b in binaries}
    return [f"{', '.join(families)}: {Path(build) / 'bench' / name} is not built"
            for name, families in BINARY_FAMILIES.items() if name not in present]


def compare_all(torch, F, binaries, args):
    """Ours then torch's for every benchmark name; returns (rows, what was skipped and why)."""
    rows, skipped = [], []
    for binary in binaries:
        for name in list_benchmarks(binary, args.filter):
            clean = GB_SUFFIX.sub("", name)
            if parse_name(name)[0] not in TORCH_CASES:
                skipped.append(f"{clean}: no PyTorch equivalent in this script")
                continue
            try:
                ours = run_ours(binary, name, args.repetitions)
            except (subprocess.CalledProcessError, RuntimeError) as e:
                skipped.append(f"{clean}: {binary.name} failed ({e})")
                continue
            theirs = run_torch(torch, F, name, args.repetitions, args.min_time)
            rows.append(add_derived({"name": clean, "ours_ms": ours, "torch_ms": theirs},
                                    PEAK_GFLOPS[args.isa]))
            print(f"  {clean}: ours {ours:.3f} ms, torch {theirs:.3f} ms", file=sys.stderr,
                  flush=True)
    return rows, skipped


def main():
    args = parse_args()
    ensure_dispatch(args.isa)
    import torch
    import torch.nn.functional as F
    torch.set_num_threads(TORCH_THREADS)
    info = machine_info(torch, torch_blas(torch), args.isa)

    binaries = find_binaries(args.build)
    rows, skipped = compare_all(torch, F, binaries, args)
    info["load"] += f" .. {load_average()}"
    info["ours"] = ", ".join(sorted(OURS_KERNELS)) or "?"
    skipped += missing_binaries(args.build, binaries)

    if not rows:
        for line in skipped:
            print("skipped:", line)
        sys.exit(f"compare_torch: no benchmark ran (filter {args.filter!r}, build {args.build}): "
                 "nothing to compare")
    print_table(info, rows, skipped)
    out_dir = Path(args.build) / "bench"
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json(out_dir / "compare.json", rows)
    write_markdown(out_dir / "compare.md", info, rows, skipped, args.repetitions)
    print(f"\nwrote {out_dir / 'compare.json'} and {out_dir / 'compare.md'}")


if __name__ == "__main__":
    main()
