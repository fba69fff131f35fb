"""Typed access to viser's GUI widgets where viser's own annotations fall short."""

from __future__ import annotations

from typing import TypeVar

import viser

T = TypeVar("T")


def set_value(handle: viser.GuiInputHandle[T], value: T) -> None:
    """Show `value` in the widget `handle` (and send it to every client), as `handle.value =
    value` does.

    The one place that assigns a widget's `value`: in viser 1.1 (`viser/_gui_handles.py`,
    `_GuiInputHandle`) a method sits between the `value` getter and its `@value.setter`, so
    mypy does not see the setter and reports every assignment as "Property "value" defined in
    "_GuiInputHandle" is read-only". At run time the setter is there and this is the documented
    way to set a widget. When viser declares them together, the ignore below becomes unused
    (mypy's warn_unused_ignores says so) and the callers can assign directly again.
    """
    handle.value = value  # type: ignore[misc]  # viser 1.1: setter hidden from mypy (above)
