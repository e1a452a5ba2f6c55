"""``python -m icemelt`` (and the ``icemelt`` script) runs the command line
(:func:`icemelt.app.cli.main`), with stop signals handled from the very start: a Ctrl-C
or SIGTERM while the libraries are still being imported prints one line and exits
with 128 + the signal's number."""
import sys

from icemelt.app.interrupt import Interrupted, signals_raise


def main() -> int:
    with signals_raise():
        try:
            # imported inside the signal guard, not at the top: a Ctrl-C or SIGTERM while
            # the libraries load (seconds on a cold machine) must print one line
            from icemelt.app.cli import main as cli_main
            return cli_main()
        except Interrupted as e:  # while importing (cli_main reports its own)
            print(f"icemelt: interrupted ({e.name}) while starting", file=sys.stderr)
            return e.exit_code


if __name__ == "__main__":
    raise SystemExit(main())
