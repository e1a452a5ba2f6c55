"""Run outputs: the run folder and its log (:mod:`icemelt.io.run_dir`) and particle
files (:mod:`icemelt.io.particles`). Works on numpy arrays; runs no Taichi kernel."""
from icemelt.io.particles import read_ply, without_walls, write_npz, write_ply
from icemelt.io.run_dir import FrameLog, RunDir, RunDirError, frame_record, read_log

__all__ = ["FrameLog", "RunDir", "RunDirError", "frame_record", "read_log", "read_ply",
           "without_walls", "write_npz", "write_ply"]
