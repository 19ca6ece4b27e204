/* SPDX-License-Identifier: GPL-3.0-or-later */
/* The brick payload decoder the browser runs: the same checks as the Rust decoder
 * (crates/codec/src/payload.rs, mask.rs, lib.rs), in the same order, then for ZFP payloads
 * libzfp's own zfp_decompress on a zero-padded copy of the stream, so a corrupt stream can
 * never make ZFP read past it, and for SZ3 payloads the codec's own SZ3 decoder
 * (crates/codec/sz3/cvol_sz3_decode.c, the file the server links). Compiled to WebAssembly
 * with clang and wasi-libc by build.rs; it imports nothing. Errors leave a sentence in
 * cvol_error_message(). */
#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cvol_sz3.h"
#include "zfp.h"
#include "zstd.h"

#define HEADER_BYTES 44u
#define MAX_VOXELS (256u * 256u * 256u)

enum {
    CVOL_OK = 0,
    CVOL_MALFORMED = -1,
    CVOL_WRONG_LENGTH = -2,
    CVOL_OUT_OF_MEMORY = -3,
};

static char error_message[256];
static zfp_stream* zfp;
static zfp_field* field;
static uint8_t* padded;
static size_t padded_capacity;
/* An SZ3 payload's run lists, inflated from their zstd frame (flag 1). */
static uint8_t* runs;
static size_t runs_capacity;

const char* cvol_error_message(void) {
    return error_message;
}

static int fail(int code, const char* format, ...) {
    va_list arguments;
    va_start(arguments, format);
    vsnprintf(error_message, sizeof error_message, format, arguments);
    va_end(arguments);
    return code;
}

static uint32_t read_u32(const uint8_t* bytes) {
    return (uint32_t)bytes[0] | (uint32_t)bytes[1] << 8 | (uint32_t)bytes[2] << 16 | (uint32_t)bytes[3] << 24;
}

static int32_t read_i32(const uint8_t* bytes) {
    return (int32_t)read_u32(bytes);
}

typedef struct {
    uint32_t nx, ny, nz;
    uint8_t kind; /* 1 ZFP, 2 SZ3 */
    uint8_t mode;
    double parameter;
    const uint8_t* nan_runs;
    uint32_t nan_count;
    const uint8_t* infinity_runs;
    uint32_t infinity_count;
    const uint8_t* stream;
    uint32_t stream_bytes;
    const uint8_t* signs;
    uint32_t sign_bytes;
} header_t;

/* By wire code; check_mode has made sure a header's code indexes it. */
static const char* const mode_names[] = {"", "precision", "accuracy", "rate", "reversible"};

static int check_mode(uint8_t mode, double parameter) {
    switch (mode) {
        case 1:
            if (parameter != floor(parameter) || !(parameter >= 0.0 && parameter <= 4294967295.0))
                return fail(CVOL_MALFORMED, "precision %g is not a whole number of bits", parameter);
            if (parameter < 1.0 || parameter > 32.0)
                return fail(CVOL_MALFORMED, "precision %g is not 1-32 bits", parameter);
            return CVOL_OK;
        case 2:
            if (!isfinite(parameter) || !(parameter > 0.0))
                return fail(CVOL_MALFORMED, "accuracy %g is not a positive tolerance", parameter);
            return CVOL_OK;
        case 3:
            if (!isfinite(parameter) || !(parameter > 0.0 && parameter <= 64.0))
                return fail(CVOL_MALFORMED, "rate %g is not 0-64 bits per voxel", parameter);
            return CVOL_OK;
        case 4:
            return CVOL_OK;
        default:
            return fail(CVOL_MALFORMED, "mode %u is not 1-4", mode);
    }
}

/* Checks one run list; returns the count of flagged voxels, or a negative error. */
static int64_t check_runs(const uint8_t* runs, uint32_t count, uint64_t voxels, const char* what) {
    uint64_t total = 0, flagged = 0;
    if (count == 0)
        return 0;
    for (uint32_t index = 0; index < count; ++index) {
        int32_t run = read_i32(runs + 4 * (size_t)index);
        if (run < 0)
            return fail(CVOL_MALFORMED, "%s run %u is negative (%d)", what, index, run);
        total += (uint64_t)run;
        if (index % 2 == 1)
            flagged += (uint64_t)run;
        if (total > voxels)
            return fail(CVOL_MALFORMED, "%s runs cover more than the brick's %llu voxels", what, (unsigned long long)voxels);
    }
    if (total != voxels)
        return fail(
            CVOL_MALFORMED, "%s runs cover %llu voxels, the brick has %llu", what, (unsigned long long)total, (unsigned long long)voxels);
    return (int64_t)flagged;
}

/* Walks the flagged intervals of two run lists at once: any overlap is a voxel both NaN and
 * infinite. Both lists are already known to cover the brick exactly. */
typedef struct {
    const uint8_t* runs;
    uint32_t count, index;
    uint64_t start, end; /* the current flagged interval, [start, end) */
} flagged_cursor_t;

static int next_flagged(flagged_cursor_t* cursor) {
    while (cursor->index + 1 < cursor->count) {
        uint64_t gap = (uint64_t)read_i32(cursor->runs + 4 * (size_t)cursor->index);
        uint64_t length = (uint64_t)read_i32(cursor->runs + 4 * (size_t)(cursor->index + 1));
        cursor->start = cursor->end + gap;
        cursor->end = cursor->start + length;
        cursor->index += 2;
        if (length > 0)
            return 1;
    }
    return 0;
}

static int any_overlap(const header_t* h) {
    flagged_cursor_t nan = {h->nan_runs, h->nan_count, 0, 0, 0};
    flagged_cursor_t inf = {h->infinity_runs, h->infinity_count, 0, 0, 0};
    int more_nan = next_flagged(&nan), more_inf = next_flagged(&inf);
    while (more_nan && more_inf) {
        if (nan.start < inf.end && inf.start < nan.end)
            return 1;
        if (nan.end <= inf.end)
            more_nan = next_flagged(&nan);
        else
            more_inf = next_flagged(&inf);
    }
    return 0;
}

static int parse(const uint8_t* bytes, uint32_t length, header_t* h) {
    if (length < HEADER_BYTES)
        return fail(CVOL_MALFORMED, "%u bytes is shorter than the %u-byte header", length, HEADER_BYTES);
    if (memcmp(bytes, "CVBK", 4) != 0)
        return fail(CVOL_MALFORMED, "magic %02x %02x %02x %02x is not CVBK", bytes[0], bytes[1], bytes[2], bytes[3]);
    if (bytes[4] != 1)
        return fail(CVOL_MALFORMED, "version %u (this reader knows 1)", bytes[4]);
    if (bytes[5] != 1 && bytes[5] != 2)
        return fail(CVOL_MALFORMED, "codec kind %u is not one this decoder reads (1 ZFP, 2 SZ3)", bytes[5]);
    h->kind = bytes[5];
    uint8_t flags = bytes[7];
    if ((flags & ~1u) != 0 || (flags != 0 && h->kind != 2))
        return fail(CVOL_MALFORMED, "flags %u (0, or 1 for an SZ3 payload's compressed runs)", flags);
    h->mode = bytes[6];
    memcpy(&h->parameter, bytes + 8, 8); /* wasm32 is little-endian, as the wire is */
    int status = check_mode(h->mode, h->parameter);
    if (status != CVOL_OK)
        return status;
    if (h->kind == 2 && h->mode != 2)
        return fail(CVOL_MALFORMED, "codec sz3 has no %s mode (it has accuracy)", mode_names[h->mode]);
    h->nx = read_u32(bytes + 16);
    h->ny = read_u32(bytes + 20);
    h->nz = read_u32(bytes + 24);
    uint64_t xy = (uint64_t)h->nx * h->ny;
    /* xy < 2^64; the product with nz is checked against the limit without overflowing. */
    int too_big = h->nx == 0 || h->ny == 0 || h->nz == 0 || xy > MAX_VOXELS || xy * h->nz > MAX_VOXELS;
    if (too_big)
        return fail(CVOL_MALFORMED, "dimensions %ux%ux%u are empty or larger than %u voxels", h->nx, h->ny, h->nz, MAX_VOXELS);
    h->nan_count = read_u32(bytes + 28);
    h->infinity_count = read_u32(bytes + 32);
    h->sign_bytes = read_u32(bytes + 36);
    h->stream_bytes = read_u32(bytes + 40);
    uint64_t run_bytes = 4 * ((uint64_t)h->nan_count + h->infinity_count);
    uint64_t fixed = HEADER_BYTES + (uint64_t)h->stream_bytes + h->sign_bytes;
    uint64_t packed = run_bytes;
    if (flags) {
        /* Whatever the payload leaves between the header and the stream. */
        if ((uint64_t)length <= fixed)
            return fail(CVOL_MALFORMED, "the header's lengths add up to %llu bytes before the runs, the payload has %u",
                (unsigned long long)fixed, length);
        packed = length - fixed;
    }
    uint64_t expected = fixed + packed;
    if (expected != length)
        return fail(CVOL_MALFORMED, "the header's lengths add up to %llu bytes, the payload has %u", (unsigned long long)expected, length);
    uint64_t voxels = xy * h->nz;
    const uint8_t* run_lists = bytes + HEADER_BYTES;
    if (flags) {
        if (run_bytes > 8 * (voxels + 1))
            return fail(
                CVOL_MALFORMED, "%llu runs for a brick of %llu voxels", (unsigned long long)(run_bytes / 4), (unsigned long long)voxels);
        unsigned long long size = ZSTD_getFrameContentSize(run_lists, (size_t)packed);
        if (size == ZSTD_CONTENTSIZE_ERROR)
            return fail(CVOL_MALFORMED, "the compressed runs are not a zstd frame");
        if (size != run_bytes)
            return fail(
                CVOL_MALFORMED, "the compressed runs inflate to %llu bytes, the header says %llu", size, (unsigned long long)run_bytes);
        if (runs_capacity < run_bytes) {
            free(runs);
            runs = malloc((size_t)run_bytes);
            runs_capacity = runs ? (size_t)run_bytes : 0;
            if (!runs)
                return fail(CVOL_OUT_OF_MEMORY, "no memory for %llu bytes of runs", (unsigned long long)run_bytes);
        }
        size_t got = ZSTD_decompress(runs, (size_t)run_bytes, run_lists, (size_t)packed);
        if (ZSTD_isError(got))
            return fail(CVOL_MALFORMED, "the compressed runs: %s", ZSTD_getErrorName(got));
        if (got != run_bytes)
            return fail(
                CVOL_MALFORMED, "the compressed runs inflate to %zu bytes, the header says %llu", got, (unsigned long long)run_bytes);
        run_lists = runs;
    }
    h->nan_runs = run_lists;
    h->infinity_runs = h->nan_runs + 4 * (size_t)h->nan_count;
    h->stream = bytes + HEADER_BYTES + (size_t)packed;
    h->signs = h->stream + h->stream_bytes;
    int64_t nans = check_runs(h->nan_runs, h->nan_count, voxels, "NaN");
    if (nans < 0)
        return (int)nans;
    int64_t infinities = check_runs(h->infinity_runs, h->infinity_count, voxels, "infinity");
    if (infinities < 0)
        return (int)infinities;
    if ((uint64_t)h->sign_bytes != ((uint64_t)infinities + 7) / 8)
        return fail(CVOL_MALFORMED, "%u infinity sign bytes for %lld infinities", h->sign_bytes, (long long)infinities);
    if (h->nan_count > 0 && infinities > 0 && any_overlap(h))
        return fail(CVOL_MALFORMED, "a voxel is marked both NaN and infinite");
    return CVOL_OK;
}

/* The voxel count of a valid payload, or a negative error: the caller sizes its output. */
int32_t cvol_payload_voxels(const uint8_t* bytes, uint32_t length) {
    header_t h;
    int status = parse(bytes, length, &h);
    if (status != CVOL_OK)
        return status;
    return (int32_t)((uint64_t)h.nx * h.ny * h.nz);
}

static void apply_runs(const uint8_t* runs, uint32_t count, float* values, const header_t* h, int infinities) {
    uint64_t position = 0, sign_index = 0;
    for (uint32_t index = 0; index < count; ++index) {
        uint64_t end = position + (uint64_t)read_i32(runs + 4 * (size_t)index);
        if (index % 2 == 1) {
            for (uint64_t voxel = position; voxel < end; ++voxel) {
                if (infinities) {
                    int negative = (h->signs[sign_index / 8] >> (sign_index % 8)) & 1;
                    values[voxel] = negative ? -INFINITY : INFINITY;
                    ++sign_index;
                } else {
                    values[voxel] = NAN;
                }
            }
        }
        position = end;
    }
}

/* Decodes a binary payload into `values` (`capacity` floats, x fastest). Returns the voxel
 * count, or a negative error with cvol_error_message() saying why. */
int32_t cvol_decode(const uint8_t* bytes, uint32_t length, float* values, uint32_t capacity) {
    header_t h;
    int status = parse(bytes, length, &h);
    if (status != CVOL_OK)
        return status;
    uint64_t voxels = (uint64_t)h.nx * h.ny * h.nz;
    if (voxels != capacity)
        return fail(
            CVOL_WRONG_LENGTH, "a %ux%ux%u brick needs %llu values, not %u", h.nx, h.ny, h.nz, (unsigned long long)voxels, capacity);
    if (h.kind == 2) {
        char message[CVOL_SZ3_MESSAGE_BYTES];
        if (cvol_sz3_decode(h.stream, h.stream_bytes, h.nx, h.ny, h.nz, values, message) != 0)
            return fail(CVOL_MALFORMED, "%s", message);
        apply_runs(h.nan_runs, h.nan_count, values, &h, 0);
        apply_runs(h.infinity_runs, h.infinity_count, values, &h, 1);
        return (int32_t)voxels;
    }
    if (!zfp) {
        zfp = zfp_stream_open(NULL);
        field = zfp_field_alloc();
        if (!zfp || !field)
            return fail(CVOL_OUT_OF_MEMORY, "libzfp could not allocate a stream");
        zfp_field_set_type(field, zfp_type_float);
    }
    switch (h.mode) {
        case 1:
            zfp_stream_set_precision(zfp, (unsigned)h.parameter);
            break;
        case 2:
            zfp_stream_set_accuracy(zfp, h.parameter);
            break;
        case 3:
            zfp_stream_set_rate(zfp, h.parameter, zfp_type_float, 3, 0);
            break;
        default:
            zfp_stream_set_reversible(zfp);
            break;
    }
    zfp_field_set_size_3d(field, h.nx, h.ny, h.nz);
    size_t maximum = zfp_stream_maximum_size(zfp, field);
    if (h.stream_bytes > maximum)
        return fail(CVOL_MALFORMED, "a %s stream of %u bytes is longer than ZFP can produce for %ux%ux%u (%zu)", mode_names[h.mode],
            h.stream_bytes, h.nx, h.ny, h.nz, maximum);
    /* Zero padding to the maximum size (whole 64-bit words, plus one) bounds what ZFP reads. */
    size_t padded_length = (maximum + 7) / 8 * 8 + 8;
    if (padded_capacity < padded_length) {
        free(padded);
        padded = malloc(padded_length);
        padded_capacity = padded ? padded_length : 0;
        if (!padded)
            return fail(CVOL_OUT_OF_MEMORY, "no memory for a %zu-byte stream", padded_length);
    }
    memcpy(padded, h.stream, h.stream_bytes);
    memset(padded + h.stream_bytes, 0, padded_length - h.stream_bytes);
    zfp_field_set_pointer(field, values);
    bitstream* bits = stream_open(padded, padded_length);
    if (!bits)
        return fail(CVOL_OUT_OF_MEMORY, "no memory for a bit stream");
    zfp_stream_set_bit_stream(zfp, bits);
    zfp_stream_rewind(zfp);
    size_t consumed = zfp_decompress(zfp, field);
    zfp_stream_set_bit_stream(zfp, NULL);
    stream_close(bits);
    if (consumed == 0)
        return fail(CVOL_MALFORMED, "could not decode the stream");
    if (consumed > ((size_t)h.stream_bytes + 7) / 8 * 8)
        return fail(CVOL_MALFORMED, "the ZFP stream is %u bytes but decoding it needed %zu: it is truncated", h.stream_bytes, consumed);
    apply_runs(h.nan_runs, h.nan_count, values, &h, 0);
    apply_runs(h.infinity_runs, h.infinity_count, values, &h, 1);
    return (int32_t)voxels;
}

/* Decodes a brick's labels payload (docs/protocol.md, "Masks and sources": a width byte, then
 * a zstd frame of `count` little-endian labels of that width) into `labels`. Returns `count`,
 * or a negative error with cvol_error_message() saying why. The labels are inflated into
 * `labels` itself, then widened in place from the end. */
int32_t cvol_decode_labels(const uint8_t* bytes, uint32_t length, uint32_t* labels, uint32_t count) {
    if (length < 1)
        return fail(CVOL_MALFORMED, "labels: an empty payload");
    if (count > MAX_VOXELS)
        return fail(CVOL_MALFORMED, "labels: %u labels, more than a brick holds", count);
    uint32_t width = bytes[0];
    if (width == 0) {
        if (length != 1)
            return fail(CVOL_MALFORMED, "labels: %u bytes after a width of 0", length - 1);
        memset(labels, 0, (size_t)count * 4);
        return (int32_t)count;
    }
    if (width != 1 && width != 2 && width != 4)
        return fail(CVOL_MALFORMED, "labels: a width of %u bytes (1, 2 or 4)", width);
    size_t expected = (size_t)count * width;
    unsigned long long size = ZSTD_getFrameContentSize(bytes + 1, length - 1);
    if (size == ZSTD_CONTENTSIZE_ERROR || size == ZSTD_CONTENTSIZE_UNKNOWN || size != expected)
        return fail(CVOL_MALFORMED, "labels: not a zstd frame of %zu bytes", expected);
    uint8_t* raw = (uint8_t*)labels;
    size_t got = ZSTD_decompress(raw, expected, bytes + 1, length - 1);
    if (ZSTD_isError(got) || got != expected)
        return fail(CVOL_MALFORMED, "labels: the zstd frame does not inflate to %zu bytes", expected);
    for (uint32_t i = count; i-- > 0;) {
        uint32_t value = 0;
        for (uint32_t b = 0; b < width; b++)
            value |= (uint32_t)raw[(size_t)i * width + b] << (8 * b);
        labels[i] = value;
    }
    return (int32_t)count;
}
