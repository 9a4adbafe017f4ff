"""argparse types and checks shared by the subcommands.

Everything here is a usage error (exit 2) found while the arguments are parsed, before any
work: a count out of range, an input named on the command line that does not exist, an
output file or folder that cannot be written, an option argparse does not know. argparse
puts the option in front of a type's message (``argument -o/--output: output folder
'/sys/x' cannot be written: permission denied``).
"""

import argparse
import difflib
import tempfile
from pathlib import Path

from ...facemorph_addon.files.atomic import reason_in_words


def positive_count(text):
    """An argparse type: an integer of at least 1."""
    value = int(text) if text.strip().isdigit() else 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got {text!r}")
    return value


def output_folder(text):
    """An argparse type: a folder that exists and takes files, or can be created."""
    folder = Path(text)
    if folder.exists() and not folder.is_dir():
        raise argparse.ArgumentTypeError(f"output folder '{folder}' is not a folder")
    _check_writable(folder, f"output folder '{folder}'")
    return folder


def output_file(text):
    """An argparse type: a file that can be written (replaced if it exists) into its folder."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"output file '{path}' is a folder: name a file in it")
    if path.exists() and not path.is_file():
        raise argparse.ArgumentTypeError(f"output file '{path}' is not a regular file")
    _check_writable(path.parent, f"output file '{path}'")
    return path


def _check_writable(folder, what):
    """Raise ArgumentTypeError naming ``what`` unless a file can be created in ``folder`` or, if it
    does not exist yet, in the nearest folder on its way (tried with a nameless temporary file)."""
    absolute = folder.absolute()
    existing = next(candidate for candidate in (absolute, *absolute.parents) if candidate.exists())
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"{what} cannot be written: '{existing}' is not a folder")
    try:
        with tempfile.TemporaryFile(dir=existing):
            pass
    except OSError as error:
        where = "" if existing == absolute else f" (in '{existing}')"
        raise argparse.ArgumentTypeError(f"{what} cannot be written{where}: {reason_in_words(error)}") from None


def existing_path(what, names=()):
    """An argparse type: the path of a file or folder that exists, or one of ``names`` (e.g.
    the bundled ``ict``) as it is; ``what`` names it in the message (``"reference file"``)."""
    def convert(text):
        if text in names:
            return text
        path = Path(text)
        if not path.exists():
            raise argparse.ArgumentTypeError(f"{what} '{path}' does not exist")
        return path
    convert.__name__ = what
    return convert


def refuse_unknown(parser, unknown):
    """Exit through ``parser.error`` (its usage, exit 2) for the arguments it did not know.

    Only the unknown options are listed, each with the nearest known option: the value of an
    unknown option was taken as a positional argument, so the positionals argparse has left
    over are not to blame.
    """
    options = [argument.split("=", 1)[0] for argument in unknown if argument.startswith("-")]
    if not options:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    known = list(parser._option_string_actions)  # argparse's table of option strings
    listed = []
    for option in options:
        nearest = difflib.get_close_matches(option, known, n=1)
        listed.append(option + (f" (did you mean {nearest[0]}?)" if nearest else ""))
    parser.error(f"unrecognized option{'s' if len(options) > 1 else ''}: {', '.join(listed)}")
