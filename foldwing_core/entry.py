"""How every foldwing command line ends on a closed pipe or Ctrl-C (docs/cli.md,
"Errors and exit status"): silently, with the status a shell gives a program killed
by that signal, as ``cat`` or ``seq`` would end.  Nothing here imports numpy or ROS.
"""
from __future__ import annotations

import os
import signal
import sys
from typing import Callable, Optional

__all__ = ["EXIT_BROKEN_PIPE", "EXIT_INTERRUPTED", "guarded", "silence_stdout"]

#: stdout is a closed pipe (``foldwing … | head -c1``): 128 + SIGPIPE
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE
#: SIGINT (Ctrl-C): 128 + SIGINT
EXIT_INTERRUPTED = 128 + signal.SIGINT


def silence_stdout() -> None:
    """Point stdout's file descriptor at /dev/null, so that the interpreter's last
    flush of what is still buffered cannot fail again (and print "Exception ignored")."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):          # no stdout at all: nothing to flush either
        pass


def guarded(main: Callable[[Optional[list]], int], argv: Optional[list] = None) -> int:
    """``main(argv)``, its buffered output flushed; a closed stdout ends it with
    :data:`EXIT_BROKEN_PIPE` and Ctrl-C with :data:`EXIT_INTERRUPTED`, both without
    a traceback or a word (the shell has already shown ``^C``).

    A Ctrl-C whose KeyboardInterrupt Python cannot raise, because it came while a
    callback ran (an import lock's weakref, a finaliser: "Exception ignored in …"),
    is remembered instead: the command ends with :data:`EXIT_INTERRUPTED` all the
    same, and nothing is printed (a clean clone's CI saw ``foldwing replay`` finish
    its work and exit 1 after such a Ctrl-C)."""
    interrupted = []
    default_hook = sys.unraisablehook

    def hook(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            interrupted.append(True)
        else:
            default_hook(unraisable)
    sys.unraisablehook = hook
    try:
        code = main(argv)
        sys.stdout.flush()
        return EXIT_INTERRUPTED if interrupted else code
    except BrokenPipeError:
        silence_stdout()
        return EXIT_BROKEN_PIPE
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        sys.unraisablehook = default_hook
