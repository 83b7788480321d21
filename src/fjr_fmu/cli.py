"""fjr-cosim: command-line entry. ``main(argv) -> exit code``; imports lazily."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="fjr-cosim", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    build = sub.add_parser("build", help="build the three FMUs and system.ssp")
    build.add_argument("dest", nargs="?", default="build", help="output folder (default: build)")
    args = parser.parse_args(argv)
    try:
        if args.command == "build":
            from .build import build_system
            ssp = build_system(args.dest)
            for path in sorted(ssp.parent.glob("*.fmu")) + [ssp]:
                print(path)
        return 0
    except Exception as e:  # one clear line for the user; --debug for the rest
        if args.debug:
            raise
        print(f"fjr-cosim {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
