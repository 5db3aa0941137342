"""``python -m imucal`` and the ``imucal`` command: the error boundary is imucal/cli.py's
``main``; Ctrl-C while that module is still being imported is worded as it words it."""

import sys


def main() -> None:
    try:
        from imucal.cli import main as cli_main
    except KeyboardInterrupt:
        from imucal.errors import NOTHING_HALF_WRITTEN

        print(f"imucal: interrupted; {NOTHING_HALF_WRITTEN}", file=sys.stderr)
        raise SystemExit(130) from None
    cli_main()


if __name__ == "__main__":
    main()
