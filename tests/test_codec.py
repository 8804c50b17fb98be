"""The wire codec: numpy arrays bit-exact with dtype and shape; clear errors for garbage."""

import math

import numpy as np
import pytest

from schemas.codec import CodecError, decode, encode


@pytest.mark.parametrize("arr", [
    np.array([0.1, -0.0, math.pi, np.nextafter(1.0, 2.0), 1e-308, np.inf, np.nan]),
    np.arange(12, dtype=">i4").reshape(3, 4),
    np.array([True, False, True]),
    np.zeros((0, 3)),
    np.arange(6, dtype=np.uint8).reshape(1, 2, 3),
    np.asfortranarray(np.arange(6.0).reshape(2, 3)),
])
def test_arrays_round_trip_bit_exact(arr):
    back = decode(encode({"a": arr}))["a"]
    assert back.dtype == arr.dtype and back.shape == arr.shape
    assert back.tobytes() == np.ascontiguousarray(arr).tobytes()
    assert back.flags.writeable


def test_plain_values_and_numpy_scalars():
    obj = {"i": np.int64(7), "f": np.float64(0.1), "t": (1, 2.5), "s": "x", "b": b"\x00", "n": None}
    assert decode(encode(obj)) == {"i": 7, "f": 0.1, "t": [1, 2.5], "s": "x", "b": b"\x00", "n": None}


@pytest.mark.parametrize("data", [b"", b"\xc1", b"\x92\x01", b"\xd4\x05\x00", b"\x81\xa1a\xc7\x03\x01abc"])
def test_garbage_raises_codec_error(data):
    with pytest.raises(CodecError):
        decode(data)


def test_array_with_wrong_byte_count_is_rejected():
    import msgpack

    bad = msgpack.ExtType(1, msgpack.packb(["<f8", [3], b"\x00" * 16], use_bin_type=True))
    with pytest.raises(CodecError, match="does not match"):
        decode(msgpack.packb(bad))


def test_object_arrays_are_refused():
    with pytest.raises(TypeError):
        encode(np.array([object()]))
