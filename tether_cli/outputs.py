"""The output-place checks of every command live in :mod:`msgs_conv.outputs` (the library, so
that the Python API :mod:`tether_sim` checks the same places with the same messages); this name
stays for the commands that import it from here."""
from msgs_conv.outputs import OutputError, check_output_dir, check_output_file  # noqa: F401

__all__ = ["OutputError", "check_output_dir", "check_output_file"]
