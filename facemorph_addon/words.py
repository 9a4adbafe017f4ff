"""Lists in messages, in words: ``anna, ben`` rather than a Python list's ``['anna', 'ben']``."""

LISTED_NAMES = 10
"""A message lists at most this many names, then how many more there are."""


def listed_names(names, shown=LISTED_NAMES):
    """``names`` (strings) for a message: the first ``shown`` separated by commas, then a
    count of the rest (``a, b, ... and 3 more``)."""
    names = [str(name) for name in names]
    listed = ", ".join(names[:shown])
    return listed + (f" and {len(names) - shown} more" if len(names) > shown else "")
