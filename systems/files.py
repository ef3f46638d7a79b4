"""Output files: checked up front, written atomically.

The implementation is ``armstack.models.files`` (the bottom layer, so that
models, systems and scripts write files one way); it is re-exported here for
the Drake layer and the tasks above it.
"""

from armstack.models.files import atomic_write, atomic_write_text, check_writable, sigterm_as_exit

__all__ = ["atomic_write", "atomic_write_text", "check_writable", "sigterm_as_exit"]
