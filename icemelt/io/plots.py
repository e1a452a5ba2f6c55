"""Plots of a run's ``log.jsonl`` against simulated time, as PNG files.

``RUN_DIR/plots/``::

    melted_fraction.png     melted fraction of the initial ice (-)
    thermal_energy.png      thermal energy (J, enthalpy from ice at the melting point)
    mean_temperature.png    mean temperature per kind (degC)
    counts.png              particles per kind (-)
    stage_times.png         wall time per solver stage and frame (s)
    bodies.png              rigid ice: melted fraction and number of bodies (-)
    body_heights.png        rigid ice: height of each body's centre of mass (m)

Matplotlib draws through its Agg canvas directly, so no GUI backend is chosen and
the global ``matplotlib.use`` state is left alone. Records without a key (older logs,
a solver without heat) leave that plot out.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Callable, Dict, List, Mapping, Optional, Sequence, Tuple

from icemelt.io.run_dir import LOG_FILE, RunDirError, read_log

log = logging.getLogger(__name__)

PLOTS_DIR = "plots"
#: Picture size in pixels (width, height) at DPI.
SIZE_PX = (960, 540)
DPI = 120
_KIND_COLORS = {"water": "tab:blue", "air": "tab:gray", "ice": "tab:cyan", "solid": "tab:brown"}


def _series(records: Sequence[Mapping], get: Callable[[Mapping], Optional[float]]):
    """(t, y) of the records where ``get`` gives a number."""
    t, y = [], []
    for r in records:
        try:
            v = get(r)
        except (KeyError, TypeError):
            v = None
        if isinstance(v, (int, float)) and not isinstance(v, bool) and r.get("time") is not None:
            t.append(float(r["time"]))
            y.append(float(v))
    return t, y


def _multi(records, key: str) -> Dict[str, Tuple[List[float], List[float]]]:
    """Per-name series of a dict-valued key (counts, mean_temperature, stages)."""
    names: List[str] = []
    for r in records:
        for name in (r.get(key) or {}):
            if name not in names:
                names.append(name)
    out = {}
    for name in names:
        t, y = _series(records, lambda r, n=name: r[key][n])
        if t:
            out[name] = (t, y)
    return out


def _save(fig, path: Path) -> Path:
    # lazy: importing matplotlib writes ~/.config/matplotlib and, on a fresh
    # machine, builds its font cache; only drawing a plot needs it
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}.png")
    try:
        fig.savefig(tmp, dpi=DPI, format="png")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _figure(title: str, ylabel: str):
    from matplotlib.figure import Figure  # lazy, as in _save

    fig = Figure(figsize=(SIZE_PX[0] / DPI, SIZE_PX[1] / DPI), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    ax.set_title(title)
    ax.set_xlabel("simulated time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def plot_records(records: Sequence[Mapping], out_dir, name: str = "") -> List[Path]:
    """Write the PNG plots of ``records`` (log.jsonl lines) into ``out_dir``; returns
    the files written, in the order of the module docstring."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prefix = f"{name}: " if name else ""
    written: List[Path] = []
    single = (("melted_fraction", "melted fraction of the initial ice", "melted fraction (-)"),
              ("thermal_energy", "thermal energy", "thermal energy (J)"))
    for key, title, ylabel in single:
        t, y = _series(records, lambda r, k=key: r[k])
        if not t:
            log.info("log has no %s; %s.png left out", key, key)
            continue
        fig, ax = _figure(prefix + title, ylabel)
        ax.plot(t, y, color="tab:red", marker="." if len(t) < 30 else None)
        written.append(_save(fig, out / f"{key}.png"))
    multi = (("mean_temperature", "mean temperature per kind", "temperature (degC)", False),
             ("counts", "particles per kind", "particles (-)", False),
             ("stages", "wall time per stage and frame", "wall time (s)", True))
    for key, title, ylabel, log_y in multi:
        series = _multi(records, key)
        if not series:
            log.info("log has no %s; left out", key)
            continue
        fig, ax = _figure(prefix + title, ylabel)
        for label, (t, y) in series.items():
            ax.plot(t, y, label=label, color=_KIND_COLORS.get(label),
                    marker="." if len(t) < 30 else None)
        if log_y and all(v > 0 for _, y in series.values() for v in y):
            ax.set_yscale("log")
        ax.legend(loc="best", fontsize="small")
        written.append(_save(fig, out / f"{'stage_times' if key == 'stages' else key}.png"))
    written += _body_plots(records, out, prefix)
    return written


def _body_heights(records) -> Dict[int, Tuple[List[float], List[float]]]:
    """Per body index, (t, z of its centre of mass), from body_ids/body_positions."""
    out: Dict[int, Tuple[List[float], List[float]]] = {}
    for r in records:
        ids, pos = r.get("body_ids"), r.get("body_positions")
        if not isinstance(ids, list) or not isinstance(pos, list) or r.get("time") is None:
            continue
        for b, c in zip(ids, pos):
            try:
                z = float(c[2])
            except (TypeError, ValueError, IndexError):
                continue
            t, y = out.setdefault(int(b), ([], []))
            t.append(float(r["time"]))
            y.append(z)
    return out


def _body_plots(records, out: Path, prefix: str) -> List[Path]:
    """bodies.png and body_heights.png of a run with rigid ice (none without)."""
    t, n = _series(records, lambda r: r["bodies"])
    if not t:
        log.info("log has no bodies; bodies.png left out")
        return []
    written = []
    fig, ax = _figure(prefix + "melted fraction and rigid bodies", "melted fraction (-)")
    tm, ym = _series(records, lambda r: r["melted_fraction"])
    ax.plot(tm, ym, color="tab:red", label="melted fraction")
    ax.set_ylim(0.0, max([1e-3] + ym) * 1.1)
    ax2 = ax.twinx()
    ax2.step(t, n, where="post", color="tab:blue", label="bodies")
    ax2.set_ylabel("bodies (-)")
    ax2.set_ylim(0, max(n) + 1)
    ax.legend(handles=ax.get_lines() + ax2.get_lines(), loc="upper left", fontsize="small")
    written.append(_save(fig, out / "bodies.png"))
    heights = _body_heights(records)
    if heights:
        fig, ax = _figure(prefix + "height of each rigid body", "centre of mass z (m)")
        big = sorted(heights, key=lambda b: -len(heights[b][0]))[:12]
        for b in sorted(big):
            ax.plot(*heights[b], label=f"body {b}")
        ax.legend(loc="best", fontsize="small")
        written.append(_save(fig, out / "body_heights.png"))
    return written


def plot_run(run_root) -> List[Path]:
    """Plots of ``run_root/log.jsonl`` into ``run_root/plots/``; raises RunDirError
    (one line) when the folder or its log is missing or holds no frames."""
    root = Path(run_root)
    if not root.is_dir():
        raise RunDirError(f"{str(run_root)!r} is not a run folder (not a folder)")
    path = root / LOG_FILE
    if not path.is_file():
        raise RunDirError(f"{str(run_root)!r} is not a run folder written by icemelt run "
                          f"(no {LOG_FILE} in it)")
    try:
        records = read_log(path)
    except (ValueError, UnicodeDecodeError) as e:
        raise RunDirError(f"{path}: not a frame log ({type(e).__name__}: "
                          f"{' '.join(str(e).split())[:200]})") from None
    records = [r for r in records if isinstance(r, Mapping)]
    if not records:
        raise RunDirError(f"{path}: holds no frames yet; nothing to plot")
    return plot_records(records, root / PLOTS_DIR, name=root.name)
