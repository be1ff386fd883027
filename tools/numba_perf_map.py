#!/usr/bin/env python3
"""Name rainify's numba kernels in a ``perf`` profile, down to the instruction.

numba's machine code is JIT code: ``perf report`` shows it as ``[JIT] tid N`` addresses. Run
a script under ``perf record`` through this tool and, when the script ends, it writes
``/tmp/perf-<pid>.map`` (perf's map of JIT symbols: start, size, name) for every compiled
function of every ``compositor`` module, and a copy of each one's machine code, so that the
samples can be counted per instruction afterwards. The performance notes of issue 17
(docs/performance.md) were measured this way.

Usage::

    perf record -F 2000 -o run.data python tools/numba_perf_map.py --code-dir /tmp/code SCRIPT [ARGS...]
    perf report -i run.data --no-children --sort sym          # kernels by name
    python tools/numba_perf_map.py --annotate run.data /tmp/code compositor.gl._paths._walk

``--annotate`` prints the hottest basic blocks of one kernel (the samples of each block
between two jumps, with the block's first instruction), from ``perf script``'s addresses and
``objdump``'s disassembly of the saved code. A function's size is taken as the distance to
the next compiled function (at most 256 KiB), so the last one of a region may be too long.
"""

from __future__ import annotations

import argparse
import atexit
import collections
import ctypes
import json
import os
import runpy
import subprocess
import sys
from pathlib import Path

_MAX_SIZE = 0x40000


def _compiled_functions() -> list[tuple[int, str]]:
    """(address, "module.function") of every compiled overload of every loaded compositor kernel."""
    from numba.core.registry import CPUDispatcher

    found = set()
    for module_name, module in list(sys.modules.items()):
        if not module_name.startswith("compositor") or module is None:
            continue
        for name, obj in list(vars(module).items()):
            if not isinstance(obj, CPUDispatcher):
                continue
            for cres in obj.overloads.values():
                address = cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)
                if address:
                    found.add((address, f"{module_name}.{name}"))
    return sorted(found)


def write_map(code_dir: Path | None) -> None:
    """Write /tmp/perf-<pid>.map (and each function's code under ``code_dir``)."""
    entries = _compiled_functions()
    meta = []
    with open(f"/tmp/perf-{os.getpid()}.map", "w") as out:
        for i, (address, name) in enumerate(entries):
            size = min(entries[i + 1][0] - address if i + 1 < len(entries) else _MAX_SIZE, _MAX_SIZE)
            out.write(f"{address:x} {size:x} {name}\n")
            if code_dir is not None:
                path = code_dir / f"{name}.{address:x}.bin"
                path.write_bytes(ctypes.string_at(address, size))
                meta.append((address, size, name, str(path)))
    if code_dir is not None:
        (code_dir / f"meta-{os.getpid()}.json").write_text(json.dumps(meta))
    print(f"numba_perf_map: {len(entries)} compiled functions mapped", file=sys.stderr)


def annotate(data: str, code_dir: Path, name: str, top: int = 12) -> None:
    """Print the hottest basic blocks of kernel ``name`` in the profile ``data``."""
    metas = sorted(code_dir.glob("meta-*.json"), key=os.path.getmtime)
    if not metas:
        raise SystemExit(f"numba_perf_map: no meta-*.json in {code_dir}")
    ips = [
        int(x, 16)
        for x in subprocess.run(
            ["perf", "script", "-i", data, "-F", "ip"], capture_output=True, text=True, check=True
        ).stdout.split()
    ]
    for address, size, fn_name, path in json.loads(metas[-1].read_text()):
        if fn_name != name:
            continue
        hist = collections.Counter(ip - address for ip in ips if address <= ip < address + size)
        total = sum(hist.values())
        if not total:
            continue
        print(f"{name} at {address:#x}: {total} of {len(ips)} samples")
        dis = subprocess.run(
            ["objdump", "-D", "-b", "binary", "-mi386:x86-64", "--no-show-raw-insn", path],
            capture_output=True, text=True, check=True,
        ).stdout.splitlines()  # fmt: skip
        rows = []
        for line in dis:
            head, _, text = line.strip().partition(":")
            try:
                rows.append((int(head, 16), text.strip()))
            except ValueError:
                continue
        blocks, acc, first = [], 0, 0
        for i, (offset, text) in enumerate(rows):
            acc += hist.get(offset, 0)
            if text.startswith(("j", "ret")):
                blocks.append((acc, first, i))
                acc, first = 0, i + 1
        for acc, a, b in sorted(blocks, reverse=True)[:top]:
            share = 100 * acc / total
            print(f"{share:6.2f} %  {b - a + 1:4d} instructions from {rows[a][0]:#x}: {rows[a][1][:60]}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--code-dir", type=Path, help="also save each kernel's machine code here")
    parser.add_argument("--annotate", nargs=3, metavar=("PERF_DATA", "CODE_DIR", "KERNEL"))
    parser.add_argument("script", nargs="?")
    parser.add_argument("args", nargs=argparse.REMAINDER)
    ns = parser.parse_args()
    if ns.annotate:
        annotate(ns.annotate[0], Path(ns.annotate[1]), ns.annotate[2])
        return
    if not ns.script:
        parser.error("give a script to run (or --annotate)")
    if ns.code_dir is not None:
        ns.code_dir.mkdir(parents=True, exist_ok=True)
    atexit.register(write_map, ns.code_dir)
    sys.argv = [ns.script, *ns.args]
    runpy.run_path(ns.script, run_name="__main__")


if __name__ == "__main__":
    main()
