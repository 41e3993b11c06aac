/*
 * fxz.h: the C ABI of the fxz decoder (facial and mesh animation codec).
 *
 * Link against libfxz_ffi.so / libfxz_ffi.a, built by `cargo build -p fxz-ffi --release`
 * (a static link also needs -lpthread -ldl -lm). The library opens every .fxz file,
 * implicit basis included.
 *
 * Conventions
 *   - Functions returning int32_t return FXZ_OK (0) or one of the negative FXZ_ERR_* codes;
 *     on failure fxz_last_error() describes what went wrong.
 *   - Output buffers are caller-owned: pass the pointer and its length in elements. A NULL
 *     buffer is FXZ_ERR_NULL; a short one FXZ_ERR_BUFFER, and nothing is written.
 *   - Positions are float x, y, z per output vertex (3 * fxz_vertex_count(dec) floats), in
 *     the source asset's vertex order and model units.
 *   - No call panics or aborts across this boundary, whatever the bytes passed to fxz_open.
 *   - A decoder is immutable after fxz_open: any number of threads may call the query and
 *     decode functions on one decoder at once. fxz_close must not race with other calls.
 */
#ifndef FXZ_H
#define FXZ_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Return codes. */
#define FXZ_OK 0
/** A required pointer argument was NULL. */
#define FXZ_ERR_NULL (-1)
/** An output buffer is shorter than the call needs. */
#define FXZ_ERR_BUFFER (-2)
/** A frame or target index is out of range. */
#define FXZ_ERR_RANGE (-3)
/** The bytes are not a valid .fxz file (structure, checksum or value). */
#define FXZ_ERR_FORMAT (-4)
/** A valid file this decoder cannot read (other major version, unknown required section). */
#define FXZ_ERR_UNSUPPORTED (-5)
/** The file asks for more than the decoder's limits allow. */
#define FXZ_ERR_LIMIT (-6)
/** The call does not apply to this file (weights of a frames-mode file) or an argument is
 *  invalid (a non-finite time). */
#define FXZ_ERR_ARGUMENT (-7)
/** Internal error (a caught panic, a solver failure); the message says which. */
#define FXZ_ERR_INTERNAL (-8)

/** An open decoder. Opaque; owned by the caller between fxz_open and fxz_close. */
typedef struct FxzDecoder FxzDecoder;

/**
 * Opens a .fxz file held in memory. The bytes are copied: the caller may free them after the
 * call. On success *out receives a decoder to release with fxz_close; on failure *out is set
 * to NULL (when out is not NULL) and the code is negative. An implicit-basis file is rebuilt
 * on the machine's cores (at most 8 threads, every one joined before fxz_open returns).
 */
int32_t fxz_open(const uint8_t *bytes, size_t len, FxzDecoder **out);

/** Releases a decoder and everything it owns (target names included). NULL is ignored. */
void fxz_close(FxzDecoder *dec);

/** Output vertices per frame; 0 for NULL. */
uint32_t fxz_vertex_count(const FxzDecoder *dec);

/** Key frames; 0 for NULL. */
uint32_t fxz_frame_count(const FxzDecoder *dec);

/** Morph targets (expressions mode); 0 in frames mode and for NULL. */
uint32_t fxz_target_count(const FxzDecoder *dec);

/** Triangles; 0 for NULL. */
uint32_t fxz_triangle_count(const FxzDecoder *dec);

/** Writes 3 * fxz_triangle_count(dec) output-vertex indices (counter-clockwise triples). */
int32_t fxz_triangles(const FxzDecoder *dec, uint32_t *out, size_t out_len);

/** Time of key `frame` in seconds; NaN for NULL or an out-of-range frame. */
double fxz_frame_time(const FxzDecoder *dec, uint32_t frame);

/** Decodes key `frame` (0 <= frame < fxz_frame_count) into 3 * V floats. */
int32_t fxz_decode_frame(const FxzDecoder *dec, uint32_t frame, float *out, size_t out_len);

/** Positions at time t (seconds) with the file's interpolation, clamped to the key range;
 *  3 * V floats. */
int32_t fxz_sample(const FxzDecoder *dec, double t, float *out, size_t out_len);

/** Positions of morph target `target` at weight 1 (expressions mode); 3 * V floats. */
int32_t fxz_target_shape(const FxzDecoder *dec, uint32_t target, float *out, size_t out_len);

/** The fxz_target_count(dec) weights of key `frame` (expressions mode). */
int32_t fxz_weights(const FxzDecoder *dec, uint32_t frame, float *out, size_t out_len);

/** The fxz_target_count(dec) default weights (expressions mode): the pose the mesh shows
 *  when no animation plays (all 0 when the file stores none). */
int32_t fxz_default_weights(const FxzDecoder *dec, float *out, size_t out_len);

/** Name of target `target`: UTF-8, NUL-terminated, owned by the decoder and valid until
 *  fxz_close; NULL when out of range or for NULL. */
const char *fxz_target_name(const FxzDecoder *dec, uint32_t target);

/** The rest pose (every weight zero), 3·V floats: what targets and frames displace. */
int32_t fxz_rest(const FxzDecoder *dec, float *out, size_t out_len);

/** Interpolation between keys: 0 STEP (hold the earlier key), 1 LINEAR; FXZ_ERR_NULL for a
 *  NULL decoder. */
int32_t fxz_interpolation(const FxzDecoder *dec);

/** Allocates len bytes (8-aligned) for the caller to fill, e.g. with a file's bytes before
 *  fxz_open (a wasm host has no other way to place data in the module's memory). NULL when
 *  len is 0 or memory is exhausted. Release with fxz_free(p, len). */
uint8_t *fxz_alloc(size_t len);

/** Releases memory from fxz_alloc(len); NULL is ignored. */
void fxz_free(uint8_t *ptr, size_t len);

/** Message of the last failed call on the calling thread ("" if none). Owned by the library;
 *  valid until the next failing call on the same thread. */
const char *fxz_last_error(void);

#ifdef __cplusplus
}
#endif

#endif /* FXZ_H */
