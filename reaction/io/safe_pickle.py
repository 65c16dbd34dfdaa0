"""Reading data pickles without running code from them.

A pickle may name any importable callable, and unpickling calls it: a crafted file runs whatever
its author wants. Data sets such as InterHuman's raw SMPL files are pickles of plain containers
and numpy arrays, so only those are admitted; anything else is refused with its name.
"""

from __future__ import annotations

import pickle
from typing import IO, Any

# (module, name) of every global a numpy-array pickle needs (numpy 1.x and 2.x module paths).
_ALLOWED_GLOBALS = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
    ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.numeric", "_frombuffer"),
    ("collections", "OrderedDict"),
}


class _DataUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _ALLOWED_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refused to load {module}.{name}: data pickles may hold only numpy arrays and plain containers")


def load_data_pickle(handle: IO[bytes]) -> Any:
    """Unpickle containers (dict, list, tuple, str, numbers) and numpy arrays; refuse all else."""
    return _DataUnpickler(handle).load()
