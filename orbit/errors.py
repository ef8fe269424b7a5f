"""The one error of the orbit package."""
from __future__ import annotations


class EntryError(ValueError):
    """Input the orbit and entry computations cannot use; the message is one line for the user."""
