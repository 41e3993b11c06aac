//! The C ABI of the fxz decoder, declared in `include/fxz.h` (hand-written; `tests/header.rs`
//! checks that it declares exactly the functions exported here).
//!
//! Every entry point catches panics (none is expected; a caught one is reported as
//! `FXZ_ERR_INTERNAL`), checks every pointer and length, and records a message for
//! [`fxz_last_error`] on failure. A decoder is immutable after [`fxz_open`], so it may be
//! shared between threads for reading.
#![deny(unsafe_op_in_unsafe_fn)]

use std::cell::RefCell;
use std::ffi::{CString, c_char};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// Success.
pub const FXZ_OK: i32 = 0;
/// A required pointer argument was NULL.
pub const FXZ_ERR_NULL: i32 = -1;
/// An output buffer is shorter than the call needs.
pub const FXZ_ERR_BUFFER: i32 = -2;
/// A frame or target index is out of range.
pub const FXZ_ERR_RANGE: i32 = -3;
/// The bytes are not a valid `.fxz` file (bad structure, checksum or value).
pub const FXZ_ERR_FORMAT: i32 = -4;
/// A valid file this decoder cannot read (other major version, unknown required section,
/// implicit basis in a build without the solver).
pub const FXZ_ERR_UNSUPPORTED: i32 = -5;
/// The file asks for more than the decoder's limits allow.
pub const FXZ_ERR_LIMIT: i32 = -6;
/// The call does not apply to this file (weights or target shapes of a frames-mode file) or
/// an argument is invalid (a non-finite time).
pub const FXZ_ERR_ARGUMENT: i32 = -7;
/// An internal error (a caught panic, a solver failure); the message says which.
pub const FXZ_ERR_INTERNAL: i32 = -8;

thread_local! {
    static LAST_ERROR: RefCell<CString> = RefCell::new(CString::default());
}

fn set_error(msg: &str) {
    let c = CString::new(msg.replace('\0', " ")).unwrap_or_default();
    LAST_ERROR.with(|e| *e.borrow_mut() = c);
}

/// An open decoder: the Rust decoder plus what the C side borrows from it.
pub struct FxzDecoder {
    dec: fxz::Decoder,
    names: Vec<CString>,
    triangles: Vec<[u32; 3]>,
}

type Failure = (i32, String);

fn code_of(e: &fxz::Error) -> i32 {
    use fxz::format::FormatErrorKind;
    match e {
        fxz::Error::Format(f)
            if matches!(
                f.kind,
                FormatErrorKind::UnsupportedVersion | FormatErrorKind::UnknownRequiredSection
            ) =>
        {
            FXZ_ERR_UNSUPPORTED
        }
        fxz::Error::Format(_) => FXZ_ERR_FORMAT,
        fxz::Error::Unsupported(_) => FXZ_ERR_UNSUPPORTED,
        fxz::Error::LimitExceeded { .. } => FXZ_ERR_LIMIT,
        fxz::Error::InvalidArgument(_) => FXZ_ERR_ARGUMENT,
        _ => FXZ_ERR_INTERNAL,
    }
}

fn lib(e: fxz::Error) -> Failure {
    (code_of(&e), e.to_string())
}

/// Runs `f`, turning an error or a panic into a negative code and a message.
fn guard(f: impl FnOnce() -> Result<i32, Failure>) -> i32 {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(c)) => c,
        Ok(Err((c, m))) => {
            set_error(&m);
            c
        }
        Err(_) => {
            set_error("internal error: a panic was caught at the C boundary");
            FXZ_ERR_INTERNAL
        }
    }
}

fn decoder<'a>(dec: *const FxzDecoder) -> Result<&'a FxzDecoder, Failure> {
    // SAFETY: a non-NULL `dec` is, by the header's contract, a pointer returned by
    // `fxz_open` and not yet passed to `fxz_close`.
    unsafe { dec.as_ref() }.ok_or((FXZ_ERR_NULL, "decoder is NULL".into()))
}

/// The caller's buffer as a slice of at least `need` elements.
fn buffer<'a, T>(out: *mut T, len: usize, need: usize, what: &str) -> Result<&'a mut [T], Failure> {
    if out.is_null() {
        return Err((FXZ_ERR_NULL, format!("{what} buffer is NULL")));
    }
    if len < need {
        return Err((
            FXZ_ERR_BUFFER,
            format!("{what} buffer holds {len} values, {need} are needed"),
        ));
    }
    // SAFETY: the header requires `out` to point to `len` writable elements; `need ≤ len`.
    Ok(unsafe { std::slice::from_raw_parts_mut(out, need) })
}

/// Opens a `.fxz` file held in memory (the bytes are copied; the caller may free them).
///
/// # Safety
/// `bytes` points to `len` readable bytes; `out` to a writable pointer.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_open(bytes: *const u8, len: usize, out: *mut *mut FxzDecoder) -> i32 {
    guard(|| {
        if out.is_null() {
            return Err((FXZ_ERR_NULL, "out is NULL".into()));
        }
        // SAFETY: `out` is non-NULL and writable by contract; cleared first so a failure
        // never leaves a stale pointer behind.
        unsafe { *out = std::ptr::null_mut() };
        if bytes.is_null() {
            return Err((FXZ_ERR_NULL, "bytes is NULL".into()));
        }
        // SAFETY: `bytes` points to `len` readable bytes by contract.
        let data = unsafe { std::slice::from_raw_parts(bytes, len) };
        let dec = fxz::Decoder::new(data).map_err(lib)?;
        let names = dec
            .target_names()
            .into_iter()
            .map(|n| CString::new(n.replace('\0', " ")).unwrap_or_default())
            .collect();
        let triangles = dec.output_triangles();
        let boxed = Box::new(FxzDecoder {
            dec,
            names,
            triangles,
        });
        // SAFETY: as above.
        unsafe { *out = Box::into_raw(boxed) };
        Ok(FXZ_OK)
    })
}

/// Frees a decoder; NULL is ignored.
///
/// # Safety
/// `dec` is NULL or a pointer from [`fxz_open`] not yet closed.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_close(dec: *mut FxzDecoder) {
    let _ = catch_unwind(AssertUnwindSafe(|| {
        if !dec.is_null() {
            // SAFETY: by contract `dec` came from `Box::into_raw` in `fxz_open`.
            drop(unsafe { Box::from_raw(dec) });
        }
    }));
}

fn count(dec: *const FxzDecoder, f: impl FnOnce(&FxzDecoder) -> usize) -> u32 {
    catch_unwind(AssertUnwindSafe(|| {
        decoder(dec)
            .map(|d| u32::try_from(f(d)).unwrap_or(u32::MAX))
            .unwrap_or(0)
    }))
    .unwrap_or(0)
}

/// Output vertices per frame (0 for NULL).
///
/// # Safety
/// `dec` is NULL or an open decoder.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_vertex_count(dec: *const FxzDecoder) -> u32 {
    count(dec, |d| d.dec.vertex_count())
}

/// Key frames (0 for NULL).
///
/// # Safety
/// `dec` is NULL or an open decoder.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_frame_count(dec: *const FxzDecoder) -> u32 {
    count(dec, |d| d.dec.frame_count())
}

/// Morph targets (0 in frames mode and for NULL).
///
/// # Safety
/// `dec` is NULL or an open decoder.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_target_count(dec: *const FxzDecoder) -> u32 {
    count(dec, |d| d.dec.target_count())
}

/// Triangles (0 for NULL).
///
/// # Safety
/// `dec` is NULL or an open decoder.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_triangle_count(dec: *const FxzDecoder) -> u32 {
    count(dec, |d| d.triangles.len())
}

/// Writes 3·T output-vertex indices.
///
/// # Safety
/// `dec` is NULL or an open decoder; `out` points to `out_len` writable `u32`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_triangles(
    dec: *const FxzDecoder,
    out: *mut u32,
    out_len: usize,
) -> i32 {
    guard(|| {
        let d = decoder(dec)?;
        let o = buffer(out, out_len, 3 * d.triangles.len(), "triangle")?;
        for (c, t) in o.chunks_exact_mut(3).zip(&d.triangles) {
            c.copy_from_slice(t);
        }
        Ok(FXZ_OK)
    })
}

/// Time of key `frame` in seconds; NaN for NULL or an out-of-range frame.
///
/// # Safety
/// `dec` is NULL or an open decoder.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_frame_time(dec: *const FxzDecoder, frame: u32) -> f64 {
    catch_unwind(AssertUnwindSafe(|| match decoder(dec) {
        Ok(d) if (frame as usize) < d.dec.frame_count() => d.dec.time(frame as usize),
        Ok(_) => {
            set_error(&format!("frame {frame} is out of range"));
            f64::NAN
        }
        Err((_, m)) => {
            set_error(&m);
            f64::NAN
        }
    }))
    .unwrap_or(f64::NAN)
}

fn range(what: &str, i: u32, n: usize) -> Result<usize, Failure> {
    if (i as usize) < n {
        Ok(i as usize)
    } else {
        Err((FXZ_ERR_RANGE, format!("{what} {i} is out of range ({n})")))
    }
}

/// Decodes key `frame` into 3·V floats (x, y, z per output vertex).
///
/// # Safety
/// `dec` is NULL or an open decoder; `out` points to `out_len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_decode_frame(
    dec: *const FxzDecoder,
    frame: u32,
    out: *mut f32,
    out_len: usize,
) -> i32 {
    guard(|| {
        let d = decoder(dec)?;
        let f = range("frame", frame, d.dec.frame_count())?;
        let o = buffer(out, out_len, 3 * d.dec.vertex_count(), "position")?;
        d.dec.decode_frame(f, o).map_err(lib)?;
        Ok(FXZ_OK)
    })
}

/// The rest pose (all weights zero) into 3·V floats: what target shapes and frames are
/// displacements from.
///
/// # Safety
/// `dec` is NULL or an open decoder; `out` points to `out_len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_rest(dec: *const FxzDecoder, out: *mut f32, out_len: usize) -> i32 {
    guard(|| {
        let d = decoder(dec)?;
        let o = buffer(out, out_len, 3 * d.dec.vertex_count(), "position")?;
        d.dec.rest_shape(o).map_err(lib)?;
        Ok(FXZ_OK)
    })
}

/// How the file plays between keys: 0 STEP (hold the earlier key), 1 LINEAR; a negative
/// code for a NULL decoder.
///
/// # Safety
/// `dec` is NULL or an open decoder.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_interpolation(dec: *const FxzDecoder) -> i32 {
    guard(|| {
        let d = decoder(dec)?;
        Ok(match d.dec.info().interpolation {
            fxz::format::Interpolation::Step => 0,
            fxz::format::Interpolation::Linear => 1,
        })
    })
}

/// Positions at time `t` (seconds) with the file's interpolation, clamped to the key range.
///
/// # Safety
/// `dec` is NULL or an open decoder; `out` points to `out_len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_sample(
    dec: *const FxzDecoder,
    t: f64,
    out: *mut f32,
    out_len: usize,
) -> i32 {
    guard(|| {
        let d = decoder(dec)?;
        if d.dec.frame_count() == 0 {
            return Err((FXZ_ERR_RANGE, "the file has no keys to sample".into()));
        }
        let o = buffer(out, out_len, 3 * d.dec.vertex_count(), "position")?;
        d.dec.sample(t, o).map_err(lib)?;
        Ok(FXZ_OK)
    })
}

/// Positions of morph target `target` at weight 1 (expressions mode).
///
/// # Safety
/// `dec` is NULL or an open decoder; `out` points to `out_len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_target_shape(
    dec: *const FxzDecoder,
    target: u32,
    out: *mut f32,
    out_len: usize,
) -> i32 {
    guard(|| {
        let d = decoder(dec)?;
        let j = range("target", target, d.dec.target_count())?;
        let o = buffer(out, out_len, 3 * d.dec.vertex_count(), "position")?;
        d.dec.target_shape(j, o).map_err(lib)?;
        Ok(FXZ_OK)
    })
}

/// The K weights of key `frame` (expressions mode).
///
/// # Safety
/// `dec` is NULL or an open decoder; `out` points to `out_len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_weights(
    dec: *const FxzDecoder,
    frame: u32,
    out: *mut f32,
    out_len: usize,
) -> i32 {
    guard(|| {
        let d = decoder(dec)?;
        if d.dec.target_count() == 0 {
            return Err((FXZ_ERR_ARGUMENT, "a frames-mode file has no weights".into()));
        }
        let f = range("frame", frame, d.dec.frame_count())?;
        let o = buffer(out, out_len, d.dec.target_count(), "weight")?;
        let w = d
            .dec
            .weights(f)
            .ok_or((FXZ_ERR_RANGE, format!("frame {frame} has no weights")))?;
        for (o, w) in o.iter_mut().zip(w) {
            *o = w as f32;
        }
        Ok(FXZ_OK)
    })
}

/// The K default weights (expressions mode): the pose the mesh shows when no animation
/// plays (spec §4.13's `POSE`; all 0 in a file without it).
///
/// # Safety
/// `dec` is NULL or an open decoder; `out` points to `out_len` writable floats.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_default_weights(
    dec: *const FxzDecoder,
    out: *mut f32,
    out_len: usize,
) -> i32 {
    guard(|| {
        let d = decoder(dec)?;
        let k = d.dec.target_count();
        if k == 0 {
            return Err((FXZ_ERR_ARGUMENT, "a frames-mode file has no weights".into()));
        }
        let o = buffer(out, out_len, k, "weight")?;
        match d.dec.default_weights() {
            Some(w) => o[..k].copy_from_slice(w),
            None => o[..k].fill(0.0),
        }
        Ok(FXZ_OK)
    })
}

/// Name of morph target `target` (UTF-8, NUL-terminated, owned by the decoder and valid
/// until [`fxz_close`]); NULL when out of range.
///
/// # Safety
/// `dec` is NULL or an open decoder.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_target_name(dec: *const FxzDecoder, target: u32) -> *const c_char {
    catch_unwind(AssertUnwindSafe(|| match decoder(dec) {
        Ok(d) => match d.names.get(target as usize) {
            Some(n) => n.as_ptr(),
            None => {
                set_error(&format!(
                    "target {target} is out of range ({})",
                    d.names.len()
                ));
                std::ptr::null()
            }
        },
        Err((_, m)) => {
            set_error(&m);
            std::ptr::null()
        }
    }))
    .unwrap_or(std::ptr::null())
}

/// The message of the last failed call on this thread ("" if none); valid until the next
/// failing call on the same thread.
#[unsafe(no_mangle)]
pub extern "C" fn fxz_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ptr())
}

/// Allocates `len` bytes (aligned to 8) for the caller to fill, e.g. with a file's bytes
/// before [`fxz_open`]: a wasm host has no other way to place data in the module's memory.
/// NULL when `len` is 0 or the memory is not available. Release with [`fxz_free`].
#[unsafe(no_mangle)]
pub extern "C" fn fxz_alloc(len: usize) -> *mut u8 {
    let Ok(layout) = std::alloc::Layout::from_size_align(len, 8) else {
        return std::ptr::null_mut();
    };
    if len == 0 {
        return std::ptr::null_mut();
    }
    // SAFETY: the layout has a non-zero size (checked above).
    unsafe { std::alloc::alloc(layout) }
}

/// Releases memory from [`fxz_alloc`]; `len` must be the length it was allocated with. NULL
/// is ignored.
///
/// # Safety
/// `ptr` is NULL or came from `fxz_alloc(len)` and was not released before.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn fxz_free(ptr: *mut u8, len: usize) {
    if ptr.is_null() || len == 0 {
        return;
    }
    if let Ok(layout) = std::alloc::Layout::from_size_align(len, 8) {
        // SAFETY: the caller guarantees ptr came from fxz_alloc(len), i.e. from `alloc` with
        // this very layout, and is released once.
        unsafe { std::alloc::dealloc(ptr, layout) }
    }
}

// The decoder is read-only after open: sharing it between threads is sound.
const _: fn() = || {
    fn shareable<T: Send + Sync>() {}
    shareable::<FxzDecoder>();
};
