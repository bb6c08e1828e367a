"""Reading ``.npz`` files whose arrays hold pickled Python objects (Bench2Drive HD maps), without trusting them.

``np.load(..., allow_pickle=True)`` would run whatever the pickle names. Here the ``.npy`` member is parsed by
hand and its object payload goes through :class:`RestrictedUnpickler`, which only constructs numpy arrays,
dtypes and scalars and plain containers (dict, list, tuple, set, str, bytes, numbers, bool, None); any other
global (``os.system``, ``builtins.eval``, a class, ...) raises :class:`UnsafePickleError` before anything runs.
"""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from hipad_data.errors import HipadInputError

#: (module, name) pairs a numpy object array pickle legitimately needs.
ALLOWED_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("builtins", "dict"), ("builtins", "list"), ("builtins", "tuple"), ("builtins", "set"),
    ("builtins", "frozenset"), ("builtins", "str"), ("builtins", "bytes"), ("builtins", "int"),
    ("builtins", "float"), ("builtins", "bool"), ("builtins", "complex"),
    ("collections", "OrderedDict"), ("_codecs", "encode"),
}


class UnsafePickleError(HipadInputError):
    """The pickle names a global outside :data:`ALLOWED_GLOBALS`."""


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only the globals of :data:`ALLOWED_GLOBALS` (numpy array reconstruction and
    plain containers); any other global raises :class:`UnsafePickleError` naming ``source``."""
    def __init__(self, data: bytes, source: str) -> None:
        super().__init__(io.BytesIO(data), encoding="latin1")
        self._source = source

    def find_class(self, module: str, name: str) -> Any:
        """Resolve ``module.name`` if it is allowed; refuse anything else (no code runs from the file)."""
        if (module, name) in ALLOWED_GLOBALS:
            return super().find_class(module, name)
        raise UnsafePickleError(f"refused to unpickle {module}.{name}: only numpy arrays and plain containers are "
                                f"allowed", file=self._source, field="pickle")


def restricted_load_npz(path: str | Path) -> dict[str, Any]:
    """Every array of an ``.npz``; object arrays are decoded with the restricted unpickler."""
    p = Path(path)
    out: dict[str, Any] = {}
    try:
        with zipfile.ZipFile(p) as zf:
            for member in zf.namelist():
                if not member.endswith(".npy"):
                    continue
                with zf.open(member) as f:
                    version = np.lib.format.read_magic(f)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, fortran, dtype = read_header(f)
                    payload = f.read()
                key = member[: -len(".npy")]
                if dtype.hasobject:
                    value = RestrictedUnpickler(payload, f"{p}:{member}").load()
                    out[key] = value
                else:
                    arr = np.frombuffer(payload, dtype=dtype, count=int(np.prod(shape)) if shape else 1)
                    out[key] = arr.reshape(shape, order="F" if fortran else "C").copy()
    except UnsafePickleError:
        raise
    except (zipfile.BadZipFile, ValueError, EOFError, pickle.UnpicklingError) as e:
        raise HipadInputError(f"not a readable .npz ({e})", file=str(p)) from e
    return out
