/*
 * The C ABI checked from C (run by .ci/run against both libfxz_ffi.a and libfxz_ffi.so):
 *   check crc FILE.fxz CRC32...   every frame's little-endian f32 positions have these CRCs
 *                                 (spec/vectors/valid.json "frame_crc32")
 *   check pc2 FILE.fxz REF.pc2    every frame equals, bit for bit, the frames `fxz decode`
 *                                 wrote to REF.pc2
 *   check pose FILE.fxz W...      the default weights are these (valid.json "default_weights";
 *                                 none given: every weight 0)
 *   check errors FILE.fxz         NULL, short buffers, out-of-range indices, junk and every
 *                                 truncation of FILE give their documented codes and messages
 * Exit 0 when every check holds; prints what failed otherwise.
 */
#include "fxz.h"
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int failures = 0;
#define CHECK(cond, ...)                                                                  \
    do {                                                                                  \
        if (!(cond)) {                                                                    \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);                          \
            fprintf(stderr, __VA_ARGS__);                                                 \
            fprintf(stderr, " (last error: %s)\n", fxz_last_error());                     \
            failures++;                                                                   \
        }                                                                                 \
    } while (0)

static uint8_t *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) { perror(path); exit(2); }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    uint8_t *b = malloc(n > 0 ? (size_t)n : 1);
    if (!b || fread(b, 1, (size_t)n, f) != (size_t)n) { perror(path); exit(2); }
    fclose(f);
    *len = (size_t)n;
    return b;
}

/* CRC-32 (ISO-HDLC), as spec/FORMAT.md §2. */
static uint32_t crc32(const uint8_t *p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        c ^= p[i];
        for (int k = 0; k < 8; k++) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return ~c;
}

static FxzDecoder *open_or_die(const char *path) {
    size_t len;
    uint8_t *b = read_file(path, &len);
    FxzDecoder *d = NULL;
    int32_t rc = fxz_open(b, len, &d);
    free(b); /* the decoder copied the bytes */
    if (rc != FXZ_OK) {
        fprintf(stderr, "%s: fxz_open = %d: %s\n", path, rc, fxz_last_error());
        exit(1);
    }
    return d;
}

static int cmd_crc(const char *path, int ncrc, char **crcs) {
    FxzDecoder *d = open_or_die(path);
    uint32_t v = fxz_vertex_count(d), f = fxz_frame_count(d);
    CHECK((int)f == ncrc, "%s: %u frames, %d CRCs given", path, f, ncrc);
    float *buf = malloc(sizeof(float) * 3 * v);
    uint8_t *le = malloc(12 * (size_t)v);
    for (uint32_t i = 0; i < f && (int)i < ncrc; i++) {
        CHECK(fxz_decode_frame(d, i, buf, 3 * (size_t)v) == FXZ_OK, "decode frame %u", i);
        for (size_t k = 0; k < 3 * (size_t)v; k++) {
            uint32_t u;
            memcpy(&u, &buf[k], 4);
            for (int b = 0; b < 4; b++) le[4 * k + b] = (uint8_t)(u >> (8 * b));
        }
        uint32_t want = (uint32_t)strtoul(crcs[i], NULL, 16), got = crc32(le, 12 * (size_t)v);
        CHECK(got == want, "%s frame %u: CRC %08x, the vector records %08x", path, i, got, want);
        CHECK(!isnan(fxz_frame_time(d, i)), "frame time %u", i);
    }
    for (uint32_t j = 0; j < fxz_target_count(d); j++) {
        CHECK(fxz_target_name(d, j) != NULL, "target name %u", j);
        CHECK(fxz_target_shape(d, j, buf, 3 * (size_t)v) == FXZ_OK, "target shape %u", j);
    }
    uint32_t t = fxz_triangle_count(d);
    uint32_t *tri = malloc(sizeof(uint32_t) * 3 * (t ? t : 1));
    CHECK(fxz_triangles(d, tri, 3 * (size_t)t) == FXZ_OK, "triangles");
    for (size_t k = 0; k < 3 * (size_t)t; k++) CHECK(tri[k] < v, "triangle index %u", tri[k]);
    free(tri);
    free(buf);
    free(le);
    fxz_close(d);
    return 0;
}

static int cmd_pc2(const char *path, const char *ref) {
    FxzDecoder *d = open_or_die(path);
    size_t len;
    uint8_t *pc2 = read_file(ref, &len);
    uint32_t v = fxz_vertex_count(d), f = fxz_frame_count(d);
    CHECK(len >= 32 && memcmp(pc2, "POINTCACHE2", 11) == 0, "%s is not a PC2 file", ref);
    int32_t points, samples;
    memcpy(&points, pc2 + 16, 4);
    memcpy(&samples, pc2 + 28, 4);
    CHECK((uint32_t)points == v && (uint32_t)samples == f, "PC2 has %d x %d, the decoder %u x %u",
          points, samples, v, f);
    CHECK(len == 32 + 12 * (size_t)v * f, "PC2 length");
    float *buf = malloc(sizeof(float) * 3 * v);
    size_t differing = 0;
    for (uint32_t i = 0; i < f && len == 32 + 12 * (size_t)v * f; i++) {
        CHECK(fxz_decode_frame(d, i, buf, 3 * (size_t)v) == FXZ_OK, "decode frame %u", i);
        if (memcmp(buf, pc2 + 32 + 12 * (size_t)v * i, 12 * (size_t)v) != 0) differing++;
    }
    CHECK(differing == 0, "%zu of %u frames differ from %s", differing, f, ref);
    printf("%s: %u frames of %u vertices equal to %s\n", path, f, v, ref);
    free(buf);
    free(pc2);
    fxz_close(d);
    return 0;
}

static int cmd_errors(const char *path) {
    size_t len;
    uint8_t *b = read_file(path, &len);
    FxzDecoder *d = NULL;
    CHECK(fxz_open(NULL, len, &d) == FXZ_ERR_NULL, "NULL bytes");
    CHECK(fxz_open(b, len, NULL) == FXZ_ERR_NULL, "NULL out");
    uint8_t junk[64];
    for (int i = 0; i < 64; i++) junk[i] = (uint8_t)(i * 37 + 11);
    d = (FxzDecoder *)1;
    int32_t rc = fxz_open(junk, sizeof junk, &d);
    CHECK(rc == FXZ_ERR_FORMAT && d == NULL, "junk: %d", rc);
    CHECK(strlen(fxz_last_error()) > 0, "junk has a message");
    for (size_t k = 0; k < len; k++) {
        rc = fxz_open(b, k, &d);
        CHECK(rc < 0 && d == NULL, "prefix of %zu bytes: %d", k, rc);
    }
    uint8_t *flip = malloc(len);
    memcpy(flip, b, len);
    flip[len / 2] ^= 0x10;
    CHECK(fxz_open(flip, len, &d) == FXZ_ERR_FORMAT, "flipped byte");
    free(flip);
    CHECK(fxz_open(b, len, &d) == FXZ_OK, "open");
    uint32_t v = fxz_vertex_count(d), f = fxz_frame_count(d);
    float *buf = malloc(sizeof(float) * 3 * v);
    CHECK(fxz_decode_frame(d, 0, NULL, 3 * (size_t)v) == FXZ_ERR_NULL, "NULL buffer");
    CHECK(fxz_decode_frame(d, 0, buf, 3 * (size_t)v - 1) == FXZ_ERR_BUFFER, "short buffer");
    CHECK(fxz_decode_frame(d, f, buf, 3 * (size_t)v) == FXZ_ERR_RANGE, "frame out of range");
    CHECK(fxz_sample(d, NAN, buf, 3 * (size_t)v) == FXZ_ERR_ARGUMENT, "NaN time");
    CHECK(fxz_sample(d, -1e9, buf, 3 * (size_t)v) == FXZ_OK, "time before the first key");
    CHECK(isnan(fxz_frame_time(d, f)), "frame time out of range");
    CHECK(fxz_target_shape(d, fxz_target_count(d), buf, 3 * (size_t)v) == FXZ_ERR_RANGE,
          "target out of range");
    CHECK(fxz_target_name(d, fxz_target_count(d)) == NULL, "name out of range");
    if (fxz_target_count(d) == 0) {
        CHECK(fxz_weights(d, 0, buf, 3 * (size_t)v) == FXZ_ERR_ARGUMENT, "weights of frames");
        CHECK(fxz_default_weights(d, buf, 3 * (size_t)v) == FXZ_ERR_ARGUMENT,
              "default weights of frames");
    } else {
        CHECK(fxz_weights(d, 0, buf, fxz_target_count(d) - 1) == FXZ_ERR_BUFFER, "weights");
        CHECK(fxz_default_weights(d, buf, fxz_target_count(d) - 1) == FXZ_ERR_BUFFER,
              "default weights");
    }
    CHECK(fxz_vertex_count(NULL) == 0 && fxz_decode_frame(NULL, 0, buf, 3) == FXZ_ERR_NULL,
          "NULL decoder");
    fxz_close(NULL);
    free(buf);
    fxz_close(d);
    free(b);
    return 0;
}

static int cmd_pose(const char *path, int n, char **want) {
    FxzDecoder *d = open_or_die(path);
    uint32_t k = fxz_target_count(d);
    float *w = malloc(sizeof(float) * (k ? k : 1));
    CHECK(fxz_default_weights(d, w, k) == FXZ_OK, "%s: default weights", path);
    CHECK(n == 0 || (uint32_t)n == k, "%s: %d weights given for %u targets", path, n, k);
    for (uint32_t j = 0; j < k; j++) {
        float x = n ? strtof(want[j], NULL) : 0.0f;
        CHECK(w[j] == x, "%s: default weight %u is %g, not %g", path, j, w[j], x);
    }
    free(w);
    fxz_close(d);
    return 0;
}

int main(int argc, char **argv) {
    if (argc >= 3 && strcmp(argv[1], "crc") == 0) cmd_crc(argv[2], argc - 3, argv + 3);
    else if (argc == 4 && strcmp(argv[1], "pc2") == 0) cmd_pc2(argv[2], argv[3]);
    else if (argc >= 3 && strcmp(argv[1], "pose") == 0) cmd_pose(argv[2], argc - 3, argv + 3);
    else if (argc == 3 && strcmp(argv[1], "errors") == 0) cmd_errors(argv[2]);
    else {
        fprintf(stderr, "usage: check crc FILE CRC... | pc2 FILE REF.pc2 | pose FILE W... | errors FILE\n");
        return 2;
    }
    if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
    return failures ? 1 : 0;
}
