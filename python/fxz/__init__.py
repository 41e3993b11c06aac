"""Decoder for .fxz facial and mesh animation files.

    import fxz
    d = fxz.open("face.fxz")          # or fxz.Decoder(bytes)
    d.frame(10)                        # (V, 3) float32 positions of key 10
    d.sample(0.25)                     # at t = 0.25 s, with the file's interpolation
    d.frames()                         # (F, V, 3) every key
    d.triangles()                      # (T, 3) uint32

Errors in the file raise fxz.FxzError (a ValueError) naming the problem and its byte
offset; frame, target and clip indices out of range raise IndexError.
"""

import builtins

import numpy as np

from ._fxz import Decoder as _Decoder
from ._fxz import FxzError, __version__

__all__ = ["Decoder", "FxzError", "open", "__version__"]


def _vec3(buf, rows=None):
    a = np.frombuffer(buf, dtype="<f4")
    return a.reshape((-1, 3) if rows is None else (rows, -1, 3))


class Decoder:
    """An open .fxz file. Immutable; safe to share between threads."""

    def __init__(self, data):
        self._d = _Decoder(bytes(data))

    vertex_count = property(lambda self: self._d.vertex_count, doc="Output vertices per frame.")
    frame_count = property(lambda self: self._d.frame_count, doc="Keys of the track.")
    target_count = property(lambda self: self._d.target_count, doc="Morph targets.")
    triangle_count = property(lambda self: self._d.triangle_count, doc="Triangles.")
    mode = property(lambda self: self._d.mode, doc='"expressions", "frames" or "lattice".')
    interpolation = property(lambda self: self._d.interpolation, doc='"linear" or "step".')
    target_names = property(lambda self: self._d.target_names, doc="Target names.")
    clips = property(lambda self: self._d.clips, doc="Named clips: (name, start, end).")
    default_weights = property(
        lambda self: np.array(self._d.default_weights, dtype=np.float32),
        doc="Default weights, one per target: the pose without animation (all 0 if none).",
    )

    def __len__(self):
        return self._d.frame_count

    def time(self, i):
        """Time of key i, seconds."""
        return self._d.time(i)

    def times(self):
        """Every key's time, float64 seconds."""
        return np.frombuffer(self._d.times(), dtype="<f8")

    def frame(self, i):
        """Positions of key i, (V, 3) float32."""
        return _vec3(self._d.frame(i))

    def frames(self, start=0, count=None):
        """Positions of keys start ... start+count-1, (count, V, 3) float32."""
        if count is None:
            count = self._d.frame_count - start
        return _vec3(self._d.frames(start, count), count)

    def sample(self, t):
        """Positions at time t seconds, (V, 3) float32, clamped to the keys."""
        return _vec3(self._d.sample(float(t)))

    def sample_clip(self, clip, t):
        """Positions t seconds into clip number `clip` (clamped to the clip)."""
        return _vec3(self._d.sample_clip(clip, float(t)))

    def rest(self):
        """The rest pose, (V, 3) float32."""
        return _vec3(self._d.rest())

    def target_shape(self, j):
        """Target j's shape at weight 1, (V, 3) float32."""
        return _vec3(self._d.target_shape(j))

    def blend(self, weights):
        """Positions for one weight per target (paper eq. 7), (V, 3) float32."""
        return _vec3(self._d.blend([float(w) for w in weights]))

    def weights(self, i):
        """Weights of key i, (K,) float32 (empty in frames mode)."""
        return np.frombuffer(self._d.weights(i), dtype="<f4")

    def triangles(self):
        """Triangles over output vertices, (T, 3) uint32."""
        return np.frombuffer(self._d.triangles(), dtype="<u4").reshape(-1, 3)


def open(path):  # noqa: A001 - fxz.open("x.fxz") mirrors the builtin on purpose
    """Reads and opens a .fxz file."""
    with builtins.open(path, "rb") as f:
        return Decoder(f.read())
