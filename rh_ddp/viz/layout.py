"""How an animation page places its cases: the layouts, the one default, and the layout a caller asks for.

- ``"overlay"`` (the default): every case of a method drawn at one place, over one another, semi-transparent, with
  its base and feet paths; the title, the colour legend and the notes in a column right of the rows. The robots are
  as large as the window's height allows and the centimetres by which the gaits part are seen directly.
- ``"grid"``: one column per case, side by side, headed by its label and colour: with five cases in a 16:9 window
  the width binds and each robot is small.

``rh-ddp plan/show/simulate --html --layout`` choose it for pages built deep inside the planner: the command runs
under :func:`page_layout`, and :func:`rh_ddp.viz.meshcat.animate_cases` called without ``layout`` takes
:func:`current_layout`. This module imports nothing heavy, so the command line reads its choices cheaply.
"""

from __future__ import annotations

import contextlib
import contextvars

from ..errors import ShapeError

#: The layouts an animation page can have.
LAYOUTS = ("overlay", "grid")
#: The layout of every page nobody chose one for (the library's, the command line's and the demos').
DEFAULT_LAYOUT = "overlay"

_chosen: contextvars.ContextVar[str | None] = contextvars.ContextVar("rh_ddp_page_layout", default=None)


def checked_layout(layout: str) -> str:
    """``layout`` if it is one of :data:`LAYOUTS`; otherwise a ShapeError in one sentence."""
    if layout not in LAYOUTS:
        raise ShapeError(f"layout must be 'grid' or 'overlay', got {layout!r}.")
    return layout


def current_layout() -> str:
    """The layout chosen by the innermost :func:`page_layout`, else :data:`DEFAULT_LAYOUT`."""
    chosen = _chosen.get()
    return DEFAULT_LAYOUT if chosen is None else chosen


@contextlib.contextmanager
def page_layout(layout: str | None):
    """Within the block, animations drawn without a ``layout`` argument use ``layout`` (None: the default)."""
    token = _chosen.set(None if layout is None else checked_layout(layout))
    try:
        yield
    finally:
        _chosen.reset(token)
