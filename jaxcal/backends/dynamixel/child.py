"""A child process for the virtual bus and its physics: a fresh interpreter (not fork: never fork
a process that runs JAX; not multiprocessing's spawn: it re-imports the caller's ``__main__``)
running one function of a jaxcal module, connected to the caller by a socketpair."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from multiprocessing.connection import Connection
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parents[3])  # the folder that holds the jaxcal package


def start_child(module: str, function: str) -> tuple[subprocess.Popen, Connection]:
    """``module.function(fd)`` in a new interpreter; returns (the process, our end of the
    connection, whose other end is ``fd`` there)."""
    ours, theirs = socket.socketpair()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [_ROOT, env.get("PYTHONPATH")]))
    code = f"from {module} import {function}; {function}({theirs.fileno()})"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], pass_fds=[theirs.fileno()], env=env, stdin=subprocess.DEVNULL
    )
    theirs.close()
    return proc, Connection(ours.detach())
