"""Whether a ``wp.Tape`` is recording now: the one place that reads Warp's private runtime for it.

Warp (1.19-1.20) has no public query for the active tape; ``wp.Tape.__enter__`` sets
``wp._src.context.runtime.tape``. If a Warp release moves it, only this function changes.
"""

from __future__ import annotations

import warp as wp


def recording_tape():
    """The ``wp.Tape`` recording launches now, or None."""
    return wp._src.context.runtime.tape
