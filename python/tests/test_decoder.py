"""The Python decoder against spec/vectors and against `fxz decode`.

Run: pytest python/tests (after `maturin develop` or installing the wheel). The corpus check
needs FXZ_TEST_FXZ and FXZ_TEST_PC2 (a .fxz and the .pc2 `fxz decode` wrote from it); under
CI=true their absence is a failure, elsewhere a skip.
"""

import json
import os
import pathlib
import re
import struct
import threading
import zlib

import numpy as np
import pytest

import fxz

VECTORS = pathlib.Path(__file__).resolve().parents[2] / "spec" / "vectors"


def crc(a):
    return "%08x" % (zlib.crc32(np.ascontiguousarray(a, dtype="<f4").tobytes()) & 0xFFFFFFFF)


def valid():
    return json.loads((VECTORS / "valid.json").read_text())


@pytest.mark.parametrize("v", valid(), ids=lambda v: v["file"])
def test_valid_vectors_decode_to_their_crcs(v):
    d = fxz.open(VECTORS / v["file"])
    info = v["info"]
    assert d.vertex_count == info["vertices"]
    assert d.frame_count == info["frames"]
    assert d.target_count == info["targets"]
    assert d.triangle_count == info["triangles"]
    assert d.mode == info["mode"]
    assert d.interpolation == v["interpolation"]
    assert len(d) == info["frames"]
    if info["names"]:
        assert d.target_names == info["names"]
    pose = info["default_weights"] or [0.0] * info["targets"]
    assert np.array_equal(d.default_weights, np.array(pose, dtype=np.float32)), v["file"]
    for f, want in enumerate(v["frame_crc32"]):
        x = d.frame(f)
        assert x.shape == (d.vertex_count, 3) and x.dtype == np.float32
        assert crc(x) == want, f"{v['file']} frame {f}"
        assert np.array_equal(x.ravel(), np.array(v["frames"][f], dtype=np.float32))
    for s in v["sample_crc32"]:
        assert crc(d.sample(s["t"])) == s["crc32"], f"{v['file']} sample({s['t']})"
    if d.frame_count:
        every = d.frames()
        assert every.shape == (d.frame_count, d.vertex_count, 3)
        assert np.array_equal(every[-1], d.frame(d.frame_count - 1))
        assert d.times().shape == (d.frame_count,)
    tris = d.triangles()
    assert tris.shape == (d.triangle_count, 3) and int(tris.max()) < d.vertex_count
    if d.target_count:
        # One-hot blend is the target's shape; the rest pose is the all-zero blend.
        one = [0.0] * d.target_count
        one[0] = 1.0
        assert np.array_equal(d.blend(one), d.target_shape(0))
        assert np.array_equal(d.blend([0.0] * d.target_count), d.rest())


@pytest.mark.parametrize(
    "v", json.loads((VECTORS / "invalid.json").read_text()), ids=lambda v: v["file"]
)
def test_invalid_vectors_raise_their_error(v):
    # The phrase is literal text ("beyond 2^64"), not a pattern; the kind is named too.
    with pytest.raises(fxz.FxzError, match=re.escape(v["error"])) as e:
        fxz.open(VECTORS / v["file"])
    assert f"({v['kind']})" in str(e.value)


def test_junk_and_every_prefix_raise_not_crash():
    data = (VECTORS / "expr_implicit_residual.fxz").read_bytes()
    for n in range(len(data)):
        with pytest.raises(fxz.FxzError):
            fxz.Decoder(data[:n])
    with pytest.raises(fxz.FxzError):
        fxz.Decoder(b"\x89FXZ\r\n\x1a\n" + b"\xff" * 200)
    assert isinstance(fxz.FxzError("x"), ValueError)


def test_indices_out_of_range_are_index_errors():
    d = fxz.open(VECTORS / "expr_stored.fxz")
    for call in (
        lambda: d.frame(d.frame_count),
        lambda: d.time(10**9),
        lambda: d.target_shape(d.target_count),
        lambda: d.frames(1, d.frame_count),
        lambda: d.sample_clip(99, 0.0),
        lambda: d.weights(d.frame_count),
    ):
        with pytest.raises(IndexError):
            call()
    with pytest.raises(fxz.FxzError):
        d.blend([1.0])  # one weight for several targets
    with pytest.raises(fxz.FxzError):
        d.sample(float("nan"))


def test_threads_share_one_decoder():
    d = fxz.open(VECTORS / "frames_stored_residual.fxz")
    want = [crc(d.frame(f)) for f in range(d.frame_count)]
    got = {}

    def work(k):
        got[k] = [crc(d.frame(f)) for f in range(d.frame_count)]

    ts = [threading.Thread(target=work, args=(k,)) for k in range(4)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert all(g == want for g in got.values()) and len(got) == 4


def read_pc2(path):
    b = pathlib.Path(path).read_bytes()
    assert b[:12] == b"POINTCACHE2\0"
    _, points, _, _, frames = struct.unpack_from("<iiffi", b, 12)
    return np.frombuffer(b, dtype="<f4", offset=32).reshape(frames, points, 3)


def test_a_corpus_file_decodes_to_the_same_floats_as_fxz_decode():
    f, p = os.environ.get("FXZ_TEST_FXZ"), os.environ.get("FXZ_TEST_PC2")
    if not (f and p):
        if os.environ.get("CI") == "true":
            pytest.fail("FXZ_TEST_FXZ and FXZ_TEST_PC2 must name a .fxz and its decoded .pc2")
        pytest.skip("set FXZ_TEST_FXZ and FXZ_TEST_PC2 to check a corpus file")
    d = fxz.open(f)
    want = read_pc2(p)
    got = d.frames()
    assert got.shape == want.shape
    assert np.array_equal(got, want), "frames differ from fxz decode's"
