"""placeholder"""
import contextlib
enabled = True
@contextlib.contextmanager
def disabled():
    global enabled
    was, enabled = enabled, False
    try:
        yield
    finally:
        enabled = was
