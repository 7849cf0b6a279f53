"""The PyBullet simulation: world, wrist camera, arm, task scenes and scripted experts."""
import ctypes
import os
import sys


def _import_pybullet_quietly() -> None:
    """PyBullet printf's a build banner on import; library code should not print, so it goes to /dev/null."""
    if "pybullet" in sys.modules:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    devnull = os.open(os.devnull, os.O_WRONLY)
    for fd in saved:
        os.dup2(devnull, fd)
    try:
        import pybullet  # noqa: F401
    finally:
        ctypes.CDLL(None).fflush(None)
        for fd, orig in saved.items():
            os.dup2(orig, fd)
            os.close(orig)
        os.close(devnull)


_import_pybullet_quietly()
