#!/usr/bin/python3
"""Which broadcasts of a constant from a general register does the library's assembly hold?

usage: /usr/bin/python3 tools/asm_broadcast_scan.py BUILD_DIR [--keep-slp]

GCC 12.2 with AVX-512 stores some 32-byte blocks of constants as a `vpbroadcastq` of their first
8 bytes (cmake/constant_store_probe.cpp): `movl $1065353216, %ecx; vpbroadcastq %rcx, %ymm0` for
{1, 0, 1, 0, 0, 0, 0, 0}. This compiles every library and tool translation unit of BUILD_DIR's
compile_commands.json to assembly (tests and benchmarks left out), without -fno-tree-slp-vectorize
unless --keep-slp, and lists each `vpbroadcastq %reg, %ymm/%zmm` whose register was loaded with an
immediate a few instructions before: the translation unit, the function and the immediate. A
uniform constant (a loop step, a product's 1) is right; an immediate holding a float's bit pattern
is the bug's shape, to be read in the source. docs/BENCHMARKS.md section 13 reports one run. Uses
both cores (two compilers at a time).
"""
import json
import os
import re
import shlex
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

WIDE = {"rax": "eax", "rbx": "ebx", "rcx": "ecx", "rdx": "edx", "rsi": "esi", "rdi": "edi"}


def assembly_commands(build_dir, out_dir, keep_slp):
    entries = json.load(open(os.path.join(build_dir, "compile_commands.json")))
    for i, e in enumerate(entries):
        if "/tests/" in e["file"] or "/bench/" in e["file"]:
            continue
        args = shlex.split(e["command"])
        if not keep_slp:
            args = [a for a in args if a != "-fno-tree-slp-vectorize"]
        args[args.index("-o") + 1] = os.path.join(out_dir, "%03d.s" % i)
        args[args.index("-c")] = "-S"
        yield e["directory"], args, e["file"], os.path.join(out_dir, "%03d.s" % i)


def broadcasts(asm_path):
    lines = open(asm_path).read().split("\n")
    function = None
    for i, line in enumerate(lines):
        if re.match(r"^[_A-Za-z][\w.$]*:", line):
            function = line[:-1]
        m = re.search(r"vpbroadcastq\s+%(r\w+),\s*%([yz]mm\d+)", line)
        if not m:
            continue
        reg = m.group(1)
        names = (reg, WIDE.get(reg, reg + "d"))
        for j in range(i - 1, max(0, i - 12), -1):
            load = re.search(r"mov(?:l|q|absq)\s+\$(-?\d+),\s*%(\w+)", lines[j])
            if load and load.group(2) in names:
                yield function, int(load.group(1)), m.group(2)
                break


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    build_dir, keep_slp = sys.argv[1], "--keep-slp" in sys.argv[2:]
    with tempfile.TemporaryDirectory() as out_dir:
        jobs = list(assembly_commands(build_dir, out_dir, keep_slp))

        def compile_one(job):
            directory, args, source, _ = job
            done = subprocess.run(args, cwd=directory, capture_output=True, text=True)
            if done.returncode != 0:
                sys.exit(f"{source}: the compiler failed:\n{done.stderr}")

        with ThreadPoolExecutor(2) as pool:
            list(pool.map(compile_one, jobs))
        print(f"{len(jobs)} translation units compiled to assembly")
        for _, _, source, asm in jobs:
            found = list(broadcasts(asm))
            if not found:
                continue
            values = sorted({v for _, v, _ in found})
            print(f"{os.path.relpath(source)}: {len(found)} broadcasts of immediates {values}")


if __name__ == "__main__":
    main()
