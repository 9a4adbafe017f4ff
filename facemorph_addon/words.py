"""Lists in messages, in words: ``anna, ben`` rather than a Python list's ``['anna', 'ben']``."""

LISTED_NAMES = 10
"""A message lists at most this many names, then how many more there are."""


def listed_names(names):
    """``names`` (strings) for a message: the first :data:`LISTED_NAMES` separated by commas,
    then a count of the rest (``a, b, ... and 3 more``)."""
    names = [str(name) for name in names]
    shown = ", ".join(names[:LISTED_NAMES])
    return shown + (f" and {len(names) - LISTED_NAMES} more" if len(names) > LISTED_NAMES else "")
