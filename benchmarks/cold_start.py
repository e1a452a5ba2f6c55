"""The main job on a fresh machine: every kernel's first call, time to the first picture,
peak memory, with an empty offline cache and then with the cache it left.

    python benchmarks/cold_start.py [SCENE] [--frames 2] [--warm] [--keep DIR] [--arch cpu]

Runs ``icemelt run SCENE --frames N`` (default: the shipped default scene, the main
job) in a child process whose Taichi offline cache is a new, empty temporary folder
(``TI_OFFLINE_CACHE_FILE_PATH``), then, with ``--warm``, once more on the cache the
first run left. In the child, each ``@ti.kernel``'s first call with a new set of
argument types is timed (compile or cache load, plus the launch; CPU launches are
synchronous). Prints, per run:

* a table of the kernels' first calls, slowest first, with the module that holds
  each kernel (the stage: ``sph``, ``thermal``, ``rigid``, ``render.pathtracer``,
  ...), and their total;
* Taichi's own count of seconds spent compiling (``runtime.compile_seconds``);
* the seconds from the child's start to ``particles/00000.npz`` and to
  ``frames/00000.png`` (the first picture), and the whole run's wall time;
* the child's peak resident memory (``ru_maxrss`` of the child, as
  ``/usr/bin/time -f %M`` reports it);
* the number of kernel files the run left in the cache.

The defaults time what a new user's first ``icemelt run`` compiles: frame 0's
picture and the first frames' steps. ``--frames 120`` runs the whole default scene
(kernels first needed later, such as a rigid body's split, show up there).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: What the child runs: the command line, with Kernel.__call__ wrapped to time the
#: first call of each kernel instantiation (the library itself is not changed).
CHILD = r"""
import json, sys, time
T0 = time.perf_counter()
import taichi.lang.kernel_impl as ki

_seen, _times, _orig = set(), [], ki.Kernel.__call__

def _timed(self, *args, **kwargs):
    key = (id(self), tuple(type(a).__name__ for a in args))
    if key in _seen:
        return _orig(self, *args, **kwargs)
    _seen.add(key)
    t = time.perf_counter()
    try:
        return _orig(self, *args, **kwargs)
    finally:
        _times.append((self.func.__module__, self.func.__qualname__, time.perf_counter() - t,
                       t - T0))

ki.Kernel.__call__ = _timed
from icemelt import runtime
from icemelt.app.cli import main
rc = main(sys.argv[2:])
compiled = runtime.compile_seconds()
t_end = time.perf_counter() - T0
runtime.shutdown()  # writes the cache, as at exit; timed apart
with open(sys.argv[1], "w") as f:
    json.dump({"rc": rc, "kernels": _times, "compile_s": compiled, "end_s": t_end,
               "shutdown_s": time.perf_counter() - T0 - t_end}, f)
sys.exit(rc)
"""


def run_once(scene, frames, out, cache, arch):
    """One child run; returns its figures as a dict."""
    report = Path(out) / "report.json"
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(cache), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-c", CHILD, str(report), "run"] + ([scene] if scene else []) + [
        "--frames", str(frames), "--out", str(out), "--overwrite", "--quiet", "--arch", arch]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    first = {}
    output = []
    reader = threading.Thread(target=lambda: output.extend(proc.stdout), daemon=True)
    reader.start()
    while True:  # wait4: this child's own peak memory, not the largest of all children
        pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
        for name in ("particles/00000.npz", "frames/00000.png"):
            if name not in first and any(Path(out).glob(f"*/{name}")):
                first[name] = time.perf_counter() - t0
        if pid != 0:
            break
        time.sleep(0.05)
    wall = time.perf_counter() - t0
    reader.join()
    output = "".join(output)
    code = os.waitstatus_to_exitcode(status)
    proc.returncode = code
    if code != 0 or not report.is_file():
        sys.stderr.write(output)
        raise SystemExit(f"the run failed (exit {code})")
    r = json.loads(report.read_text())
    r.update(wall=wall, first=first, peak_kb=usage.ru_maxrss, output=output,
             cache_files=len(list(Path(cache).glob("*.tic"))))
    return r


def print_report(title, r, top):
    kernels = sorted(r["kernels"], key=lambda k: -k[2])
    total = sum(k[2] for k in kernels)
    print(f"\n{title}")
    print(f"  {'kernel':<44} {'module':<36} {'first call s':>12}")
    for mod, name, sec, _at in kernels[:top]:
        print(f"  {name:<44} {mod.replace('icemelt.', ''):<36} {sec:12.2f}")
    if len(kernels) > top:
        rest = sum(k[2] for k in kernels[top:])
        print(f"  {f'({len(kernels) - top} more kernels)':<44} {'':<36} {rest:12.2f}")
    print(f"  {len(kernels)} kernel instantiations, first calls {total:.1f} s in all, "
          f"slowest {kernels[0][2] if kernels else 0:.2f} s; Taichi compile time "
          f"{r['compile_s']:.1f} s")
    first = r["first"]
    print(f"  from process start: particles/00000.npz {first.get('particles/00000.npz', float('nan')):.1f} s, "
          f"frames/00000.png {first.get('frames/00000.png', float('nan')):.1f} s, "
          f"run ended {r['end_s']:.1f} s, cache written in {r['shutdown_s']:.1f} s, "
          f"process {r['wall']:.1f} s")
    print(f"  peak RSS {r['peak_kb'] / 1024:.0f} MB; {r['cache_files']} kernel files in the cache")
    last = [line for line in r["output"].splitlines() if line.startswith("icemelt:")]
    if last:
        print(f"  run's summary: {last[-1]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene", nargs="?", default=None, help="scene (default: the main job's)")
    ap.add_argument("--frames", type=int, default=2)
    ap.add_argument("--warm", action="store_true", help="run again on the cache just written")
    ap.add_argument("--keep", default=None, help="cache folder to use and keep (default: a "
                    "temporary one, removed at the end)")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--top", type=int, default=25, help="kernels listed per table")
    ap.add_argument("--json", default=None, help="also write the figures to this file")
    args = ap.parse_args(argv)
    import platform

    with tempfile.TemporaryDirectory(prefix="icemelt-cold-") as tmp:
        cache = Path(args.keep) if args.keep else Path(tmp) / "ticache"
        if cache.exists() and any(cache.iterdir()):
            raise SystemExit(f"{cache} is not empty: a cold start needs an empty cache")
        print(f"icemelt run {args.scene or '(default scene)'} --frames {args.frames} on {args.arch}, "
              f"{os.cpu_count()} CPU cores ({platform.processor() or platform.machine()}); "
              f"cache {cache}")
        runs = {"cold": run_once(args.scene, args.frames, Path(tmp) / "cold", cache, args.arch)}
        print_report("cold (empty cache)", runs["cold"], args.top)
        if args.warm:
            runs["warm"] = run_once(args.scene, args.frames, Path(tmp) / "warm", cache, args.arch)
            print_report("warm (the cache of the cold run)", runs["warm"], args.top)
        if args.json:
            Path(args.json).write_text(json.dumps(runs, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
