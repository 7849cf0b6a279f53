"""The `compservo` command line. Each verb has --help; --json prints one JSON object as the last stdout line.

Exit status: 0 when the command did its job, 2 for a user error (one line on stderr), 1 for an internal error.
One module per verb group registers its verbs (run, tree, bank, eval, bench, cell, realism, view).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys

from executive.cli import bank, bench, cell, eval as eval_verbs, realism, run, tree, watch
from robots.errors import CompservoError


VERB_GROUPS = (bank, eval_verbs, run, tree, cell, realism, bench, watch)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="compservo", description=__doc__.splitlines()[0])
    ap.add_argument("-v", "--verbose", action="store_true", help="log progress details to stderr")
    sub = ap.add_subparsers(dest="verb", required=True, metavar="VERB")
    for group in VERB_GROUPS:
        group.register(sub)
    return ap


def _check_counts(args) -> None:
    for name in ("demos", "episodes", "trials", "iterations", "queries", "synthetic", "max_ticks", "workers", "poses"):
        v = getattr(args, name, None)
        if isinstance(v, int) and v < 1:
            raise CompservoError(f"--{name} must be at least 1, got {v}")


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        _check_counts(args)
        status = args.func(args)
        sys.stdout.flush()          # a closed pipe shows here, inside the handler below, not at exit
        return status
    except CompservoError as e:
        print(f"compservo: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("compservo: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (`compservo ... | head`): nothing more to say, and nothing went wrong.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
