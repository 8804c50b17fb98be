"""The wire codec: msgpack, with numpy arrays as an extension type.

An array travels as ``ExtType(1, msgpack([dtype.str, shape, raw bytes]))``, so it comes
back bit for bit with its dtype (byte order included) and shape; numpy scalars travel as
Python numbers, tuples as lists. Anything that cannot be decoded raises
:class:`CodecError` with what was wrong, never another exception type.

    data = encode({"p": np.zeros(3)})
    obj = decode(data)          # {"p": array([0., 0., 0.])}
"""

from __future__ import annotations

from typing import Any

import msgpack
import numpy as np

__all__ = ["CodecError", "encode", "decode", "EXT_NDARRAY"]

#: msgpack extension type code of a numpy array
EXT_NDARRAY = 1
_KINDS = "biufc"  # bool, int, uint, float, complex: no objects, strings or voids


class CodecError(ValueError):
    """Bytes that are not a message of this protocol (not msgpack, or a bad array)."""


def _default(o):
    if isinstance(o, np.ndarray):
        if o.dtype.kind not in _KINDS:
            raise TypeError(f"cannot send a numpy array of dtype {o.dtype} (only numbers and booleans)")
        a = np.ascontiguousarray(o)
        return msgpack.ExtType(EXT_NDARRAY, msgpack.packb([a.dtype.str, list(a.shape), a.tobytes()],
                                                          use_bin_type=True))
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot encode {type(o).__name__}")


def _ext_hook(code: int, data: bytes):
    if code != EXT_NDARRAY:
        raise CodecError(f"unknown msgpack extension type {code}")
    try:
        dtype, shape, buf = msgpack.unpackb(data, raw=False)
        dt = np.dtype(dtype)
    except (ValueError, TypeError, msgpack.UnpackException) as e:
        raise CodecError(f"malformed array: {e}") from None
    if dt.kind not in _KINDS:
        raise CodecError(f"array dtype {dt} is not allowed")
    if not isinstance(shape, list) or not all(isinstance(n, int) and n >= 0 for n in shape):
        raise CodecError(f"malformed array shape {shape!r}")
    if not isinstance(buf, bytes) or len(buf) != dt.itemsize * int(np.prod(shape, dtype=np.int64)):
        raise CodecError(f"array of shape {shape} and dtype {dt} does not match its {len(buf)} bytes")
    return np.frombuffer(buf, dtype=dt).reshape(shape).copy()


def encode(obj: Any) -> bytes:
    """msgpack bytes of ``obj`` (dicts, lists, numbers, strings, bytes, numpy arrays)."""
    return msgpack.packb(obj, default=_default, use_bin_type=True)


def decode(data: bytes | bytearray) -> Any:
    """The object in ``data``; raises :class:`CodecError` for anything else."""
    try:
        return msgpack.unpackb(bytes(data), ext_hook=_ext_hook, raw=False, strict_map_key=False)
    except CodecError:
        raise
    except (ValueError, TypeError, msgpack.UnpackException, RecursionError) as e:
        raise CodecError(f"not a msgpack message: {type(e).__name__}: {e}") from None
