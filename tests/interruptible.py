"""The edgeseg command as a child process that Ctrl-C reaches, for the tests that press it.

A shell starts a background job (``make test &``, ``nohup … &``) with SIGINT ignored, and a
child inherits that; Python then leaves SIGINT ignored, the child never sees KeyboardInterrupt
and runs to the end (measured: the synth Ctrl-C test fails that way, exit 0 instead of 130).
These children put Python's own SIGINT handler back before running ``python -m edgeseg``, so
the tests measure the command, not how the suite was started."""

from __future__ import annotations

import sys

_BOOT = ("import runpy, signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
         "runpy.run_module('edgeseg', run_name='__main__', alter_sys=True)")


def edgeseg_argv(*args: str) -> list[str]:
    """argv for ``subprocess``: ``python -m edgeseg ARGS`` with SIGINT handled as at a prompt."""
    return [sys.executable, "-c", _BOOT, *args]
