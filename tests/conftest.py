"""Shared by every test: Ctrl-C as an interactive process takes it.

A test suite started in the background by a shell without job control (``cmd &`` in a
script, ``nohup``) inherits SIGINT ignored, and so would every child and subprocess the
tests start: the tests of interrupted writes then wait for a child that never stops
(seen here). Python takes SIGINT as ``KeyboardInterrupt`` unless it starts ignored, so
the suite restores that; its subprocesses then start with the default disposition.
"""

import signal

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)
