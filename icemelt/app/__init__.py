"""The front ends: the command line (``cli``, ``cli_args``), the run loop with its
outputs and checkpoints (``run``), the live viewer (``viewer``), the benchmark cases
(``bench``), the progress bar (``progress``) and the stop signals (``interrupt``)."""
