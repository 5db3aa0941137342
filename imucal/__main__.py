"""``python -m imucal`` and the ``imucal`` command: the error boundary is imucal/cli.py's
``main``; Ctrl-C (or SIGTERM) while that module is still being imported is worded as it words
it."""

import sys


def main() -> None:
    from imucal.errors import install_sigterm, interrupt_exit_code

    install_sigterm()  # SIGTERM is Ctrl-C from here on (docs/conventions.md §3)
    try:
        from imucal.cli import main as cli_main
    except KeyboardInterrupt:
        from imucal.errors import NOTHING_HALF_WRITTEN

        print(f"imucal: interrupted; {NOTHING_HALF_WRITTEN}", file=sys.stderr)
        raise SystemExit(interrupt_exit_code()) from None
    cli_main()


if __name__ == "__main__":
    main()
