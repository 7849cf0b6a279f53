"""Native libraries that print straight to the process's file descriptors (PyBullet's build banner, the C++
clients of Ray and ur-rtde logging a refused connection before Python sees the error): while one of them is
called, the descriptors point at /dev/null, so what the user reads is the one-line error the caller raises."""
import ctypes
import os
import sys
from contextlib import contextmanager


@contextmanager
def native_output_silenced(fds: tuple[int, ...] = (2,)):
    sys.stdout.flush()
    sys.stderr.flush()
    saved = {fd: os.dup(fd) for fd in fds}
    devnull = os.open(os.devnull, os.O_WRONLY)
    for fd in saved:
        os.dup2(devnull, fd)
    try:
        yield
    finally:
        ctypes.CDLL(None).fflush(None)        # C stdio buffers written inside go to /dev/null too
        for fd, orig in saved.items():
            os.dup2(orig, fd)
            os.close(orig)
        os.close(devnull)
