"""Progress lines on the console, for long-running commands."""

import time


def progress(message):
    """Print one progress line with a timestamp, flushed at once."""
    print(f"[facemorph {time.strftime('%H:%M:%S')}] {message}", flush=True)
