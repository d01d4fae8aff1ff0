"""Reading ``.npy`` files that hold pickled objects (idtracker.ai's trajectory dict) without running code from them.

``np.load(allow_pickle=True)`` unpickles whatever the file says, and a pickle can
call any importable function: a crafted ``trajectories.npy`` runs arbitrary code.
:func:`load_npy` reads plain arrays with pickling disabled; an object array is
unpickled by :class:`RestrictedUnpickler`, which resolves only the handful of
globals that numpy arrays, dtypes and scalars need, and the plain containers
(dict, list, tuple, set, OrderedDict). Anything else raises
:class:`UnsafePickleError`, naming the file and the refused global; nothing from
the file is executed.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np

from lurebot_sim.trajectories.text_table import DamagedFileError

#: (module, name) pairs a trajectory pickle may reference: numpy's array/dtype/scalar
#: reconstruction (both numpy 1.x ``numpy.core`` and 2.x ``numpy._core`` paths) and plain containers.
ALLOWED_GLOBALS = frozenset(
    [(m, n) for m in ("numpy.core.multiarray", "numpy._core.multiarray") for n in ("_reconstruct", "scalar")]
    + [(m, "_frombuffer") for m in ("numpy.core.numeric", "numpy._core.numeric")]
    + [("numpy", "ndarray"), ("numpy", "dtype")]
    + [("numpy.dtypes", n) for n in ("Float64DType", "Float32DType", "Int64DType", "Int32DType", "ObjectDType",
                                       "BoolDType", "StrDType", "BytesDType", "UInt8DType", "Int8DType",
                                       "Int16DType", "UInt16DType", "UInt32DType", "UInt64DType", "Float16DType")]
    + [("builtins", n) for n in ("dict", "list", "tuple", "set", "frozenset", "str", "bytes", "bytearray",
                                 "int", "float", "complex", "bool", "slice", "range")]
    + [("collections", "OrderedDict"), ("_codecs", "encode")]
)


class UnsafePickleError(ValueError):
    """A pickled file referenced something other than numpy arrays and plain containers."""


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only :data:`ALLOWED_GLOBALS`."""

    def __init__(self, file, *, source: str = "<stream>"):
        super().__init__(file)
        self.source = source

    def find_class(self, module, name):  # noqa: D401 - pickle's hook
        if (module, name) in ALLOWED_GLOBALS:
            return super().find_class(module, name)
        raise UnsafePickleError(f"{self.source}: refused to unpickle {module}.{name}: a trajectory file may hold "
                                "only numpy arrays and plain containers (dict, list, tuple); the file was not loaded "
                                "and nothing in it was run")


def load_npy(path) -> object:
    """The content of a ``.npy`` file: an array, or for a pickled object array its (restricted) unpickled value.

    A 0-d object array (how ``np.save`` stores a dict) is returned as the object itself.
    """
    path = Path(path)
    with open(path, "rb") as f:
        try:
            version = np.lib.format.read_magic(f)
        except ValueError as exc:
            raise ValueError(f"{path}: not a .npy file ({exc})") from exc
        if version not in ((1, 0), (2, 0), (3, 0)):
            raise ValueError(f"{path}: unsupported .npy format version {version}")
        read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
            np.lib.format.read_array_header_2_0
        try:
            shape, fortran, dtype = read_header(f)
        except (ValueError, EOFError) as exc:
            raise DamagedFileError(f"{path}: truncated or damaged .npy file: its header cannot be read ({exc})") from None
        if not dtype.hasobject:
            f.seek(0)
            try:
                return np.load(f, allow_pickle=False)
            except (ValueError, EOFError) as exc:
                raise DamagedFileError(f"{path}: truncated or damaged .npy file: its header declares {shape} "
                                       f"{dtype} but the data do not ({exc})") from None
        try:
            arr = RestrictedUnpickler(io.BufferedReader(f), source=str(path)).load()
        except UnsafePickleError:
            raise
        except (EOFError, pickle.UnpicklingError) as exc:
            raise DamagedFileError(f"{path}: truncated or damaged .npy file (its pickled content ends early or is "
                                   f"corrupt: {type(exc).__name__}: {exc})") from None
        except Exception as exc:
            raise ValueError(f"{path}: unreadable pickled .npy content ({type(exc).__name__}: {exc})") from exc
    if not isinstance(arr, np.ndarray):
        raise ValueError(f"{path}: the pickled content is a {type(arr).__name__}, not a numpy array")
    if arr.dtype == object and arr.shape == ():
        return arr.item()
    return arr
