//! `fxz._fxz`: the fxz decoder for Python (PyO3). Every method returns plain Python values
//! or little-endian byte buffers; `fxz/__init__.py` wraps the buffers as numpy arrays, so
//! this crate needs no numpy headers. Opening and decoding release the GIL. PyO3 turns any
//! Rust panic into a Python exception (none is expected: the decoder never panics on input).

use pyo3::exceptions::{PyIndexError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

pyo3::create_exception!(
    _fxz,
    FxzError,
    PyValueError,
    "A .fxz file that cannot be decoded, or a call the file cannot serve."
);

fn err(e: fxz::Error) -> PyErr {
    FxzError::new_err(e.to_string())
}

/// Little-endian bytes of `n` values written by `fill` into a zeroed f32 buffer.
fn f32_bytes<'py>(
    py: Python<'py>,
    n: usize,
    fill: impl FnOnce(&mut [f32]) -> fxz::Result<()> + Send,
) -> PyResult<Bound<'py, PyBytes>> {
    let v = py.allow_threads(|| {
        let mut v = vec![0.0f32; n];
        fill(&mut v).map(|_| v)
    });
    let v = v.map_err(err)?;
    Ok(le_bytes(py, &v))
}

fn le_bytes<'py, T: Copy + ToLe>(py: Python<'py>, v: &[T]) -> Bound<'py, PyBytes> {
    let mut out = Vec::with_capacity(v.len() * T::SIZE);
    for x in v {
        x.extend_le(&mut out);
    }
    PyBytes::new(py, &out)
}

/// Values written as little-endian bytes.
trait ToLe {
    const SIZE: usize;
    fn extend_le(self, out: &mut Vec<u8>);
}

impl ToLe for f32 {
    const SIZE: usize = 4;
    fn extend_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

impl ToLe for f64 {
    const SIZE: usize = 8;
    fn extend_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

impl ToLe for u32 {
    const SIZE: usize = 4;
    fn extend_le(self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.to_le_bytes());
    }
}

/// An open .fxz file (immutable; safe to share between threads).
#[pyclass(frozen, module = "fxz._fxz")]
struct Decoder {
    inner: fxz::Decoder,
}

/// `IndexError` unless `i < count` (`what` names the kind, plural).
fn check_index(i: usize, count: usize, what: &str) -> PyResult<()> {
    if i >= count {
        return Err(PyIndexError::new_err(format!(
            "{} {i} is out of range ({count} {what})",
            what.trim_end_matches('s')
        )));
    }
    Ok(())
}

impl Decoder {
    fn check_frame(&self, i: usize) -> PyResult<()> {
        check_index(i, self.inner.frame_count(), "frames")
    }

    fn floats(&self) -> usize {
        self.inner.vertex_count() * 3
    }
}

#[pymethods]
impl Decoder {
    /// Opens the bytes of a .fxz file (rebuilding an implicit basis), within the default
    /// limits. Raises FxzError naming the problem and its byte offset.
    #[new]
    fn new(py: Python<'_>, data: &[u8]) -> PyResult<Self> {
        let inner = py.allow_threads(|| fxz::Decoder::new(data)).map_err(err)?;
        Ok(Decoder { inner })
    }

    /// Output vertices per frame.
    #[getter]
    fn vertex_count(&self) -> usize {
        self.inner.vertex_count()
    }

    /// Keys of the track.
    #[getter]
    fn frame_count(&self) -> usize {
        self.inner.frame_count()
    }

    /// Morph targets (0 in frames mode).
    #[getter]
    fn target_count(&self) -> usize {
        self.inner.target_count()
    }

    /// Triangles of the output mesh.
    #[getter]
    fn triangle_count(&self) -> usize {
        self.inner.info().triangle_count
    }

    /// "expressions", "frames" or "lattice" (a cache stored on its frames' own lattices).
    #[getter]
    fn mode(&self) -> &'static str {
        match self.inner.info().mode {
            fxz::format::Mode::Expressions => "expressions",
            fxz::format::Mode::Frames => "frames",
            fxz::format::Mode::Lattice => "lattice",
        }
    }

    /// "linear" or "step".
    #[getter]
    fn interpolation(&self) -> &'static str {
        match self.inner.info().interpolation {
            fxz::format::Interpolation::Linear => "linear",
            fxz::format::Interpolation::Step => "step",
        }
    }

    /// Target names (the file's, or target_j).
    #[getter]
    fn target_names(&self) -> Vec<String> {
        self.inner.target_names()
    }

    /// Default weights, one per target: the pose without animation (glTF's mesh weights;
    /// all 0 when the file stores none, empty in frames mode).
    #[getter]
    fn default_weights(&self) -> Vec<f32> {
        match self.inner.default_weights() {
            Some(w) => w.to_vec(),
            None => vec![0.0; self.inner.target_count()],
        }
    }

    /// Named clips as (name, start seconds, end seconds).
    #[getter]
    fn clips(&self) -> Vec<(String, f64, f64)> {
        self.inner
            .clips()
            .iter()
            .map(|c| (c.name.clone(), c.start, c.end))
            .collect()
    }

    /// Time of key i, seconds.
    fn time(&self, i: usize) -> PyResult<f64> {
        self.check_frame(i)?;
        Ok(self.inner.time(i))
    }

    /// Every key's time: float64 little-endian bytes.
    fn times<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let t: Vec<f64> = (0..self.inner.frame_count())
            .map(|f| self.inner.time(f))
            .collect();
        le_bytes(py, &t)
    }

    /// Positions of key i: 3·V float32 little-endian bytes.
    fn frame<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyBytes>> {
        self.check_frame(i)?;
        f32_bytes(py, self.floats(), |o| self.inner.decode_frame(i, o))
    }

    /// Positions of keys start … start+count−1: count·3·V float32 bytes.
    fn frames<'py>(
        &self,
        py: Python<'py>,
        start: usize,
        count: usize,
    ) -> PyResult<Bound<'py, PyBytes>> {
        if start
            .checked_add(count)
            .is_none_or(|e| e > self.inner.frame_count())
        {
            return Err(PyIndexError::new_err(format!(
                "frames {start}..{start}+{count} are out of range ({} frames)",
                self.inner.frame_count()
            )));
        }
        let n = count
            .checked_mul(self.floats())
            .ok_or_else(|| PyIndexError::new_err("too many frames"))?;
        f32_bytes(py, n, |o| self.inner.decode_range(start, count, o))
    }

    /// Positions at time t (seconds), with the file's interpolation; clamped to the keys.
    fn sample<'py>(&self, py: Python<'py>, t: f64) -> PyResult<Bound<'py, PyBytes>> {
        f32_bytes(py, self.floats(), |o| self.inner.sample(t, o))
    }

    /// Positions t seconds into clip `clip` (clamped to the clip).
    fn sample_clip<'py>(
        &self,
        py: Python<'py>,
        clip: usize,
        t: f64,
    ) -> PyResult<Bound<'py, PyBytes>> {
        check_index(clip, self.inner.clips().len(), "clips")?;
        f32_bytes(py, self.floats(), |o| self.inner.sample_clip(clip, t, o))
    }

    /// The rest pose (every weight zero).
    fn rest<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyBytes>> {
        f32_bytes(py, self.floats(), |o| self.inner.rest_shape(o))
    }

    /// Target j's shape at weight 1 (expressions mode).
    fn target_shape<'py>(&self, py: Python<'py>, j: usize) -> PyResult<Bound<'py, PyBytes>> {
        check_index(j, self.inner.target_count(), "targets")?;
        f32_bytes(py, self.floats(), |o| self.inner.target_shape(j, o))
    }

    /// Positions for caller-given weights, one per target (paper eq. 7).
    fn blend<'py>(&self, py: Python<'py>, weights: Vec<f32>) -> PyResult<Bound<'py, PyBytes>> {
        f32_bytes(py, self.floats(), |o| self.inner.blend(&weights, o))
    }

    /// Weights of key i, one per target: float32 bytes (empty in frames mode).
    fn weights<'py>(&self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyBytes>> {
        self.check_frame(i)?;
        let w: Vec<f32> = self
            .inner
            .weights(i)
            .unwrap_or_default()
            .iter()
            .map(|&x| x as f32)
            .collect();
        Ok(le_bytes(py, &w))
    }

    /// Triangles over output vertices: 3·T uint32 bytes.
    fn triangles<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        let t: Vec<u32> = self
            .inner
            .output_triangles()
            .iter()
            .flatten()
            .copied()
            .collect();
        le_bytes(py, &t)
    }
}

/// The fxz decoder.
#[pymodule]
fn _fxz(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Decoder>()?;
    m.add("FxzError", m.py().get_type::<FxzError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
