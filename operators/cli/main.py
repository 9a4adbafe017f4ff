"""The ``blender -c facemorph`` command line.

Every subcommand parses its arguments with argparse, prints progress for long work
and returns a non-zero exit code on failure. ``main(argv)`` is what Blender calls;
tests and the bpy-wheel launcher call it directly.

Exit codes: 0 done; 2 bad usage, found before any work (an unknown option, a malformed or
out-of-range value, options that would be ignored together, an input named on the
command line that does not exist, an output that cannot be written); 1 the work failed
(an input file whose content is unusable, a scan that could not be registered, a write
that failed late).
"""

import argparse
import sys
import traceback

from ...facemorph_addon.files.reads import error_text
from ..ops import build_model, fill_holes, identify, prior
from . import batch, demo, detect_landmarks, samples
from .arguments import refuse_unknown

COMMANDS = (demo, batch, detect_landmarks, build_model, fill_holes, identify, samples, prior)
"""Modules that each add one subcommand with ``add_command(subparsers)``."""

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


def build_parser():
    """The argument parser of ``blender -c facemorph``; ``parser.commands`` maps each
    subcommand's name to its parser."""
    parser = argparse.ArgumentParser(
        prog="blender -c facemorph",
        description="facemorph: register 3D face scans and build identity/expression models.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMANDS:
        module.add_command(subparsers)
    parser.commands = subparsers.choices
    return parser


def main(argv):
    """Run one subcommand; return its exit code (0 success, 1 failure, 2 usage)."""
    parser = build_parser()
    try:
        args, unknown = parser.parse_known_args(list(argv))
        if unknown:
            refuse_unknown(parser.commands.get(args.command, parser), unknown)
        if getattr(args, "check", None) is not None:
            args.check(args)
    except SystemExit as exit_request:
        return EXIT_USAGE if exit_request.code else EXIT_OK
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    try:
        return args.run(args)
    except (ValueError, OSError) as error:
        print(f"facemorph {args.command}: error: {error_text(error)}", file=sys.stderr, flush=True)
        return EXIT_FAILED
    except Exception:
        traceback.print_exc()
        print(f"facemorph {args.command}: internal error (see the traceback above)", file=sys.stderr, flush=True)
        return EXIT_FAILED
