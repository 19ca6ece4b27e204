/* SPDX-License-Identifier: GPL-3.0-or-later */
/* A decoder of SZ3's stream format (SZ3 3.3.x, data version 3.3.2) for the one configuration
 * carta-volume encodes: float32, three dimensions, the interpolation predictor (ALGO_INTERP)
 * or SZ3's own lossless fallback (ALGO_LOSSLESS), linear quantiser, Huffman coder, zstd.
 *
 * Why not SZ3's own decoder: it reads its header with unchecked memcpy and sizes what follows
 * from it, so it must never see bytes from outside. This one checks every length, index and
 * tree link before it uses it and answers a malformed stream with a message, never a read or
 * write outside its buffers. Its arithmetic is SZ3's, operation for operation, so its output
 * equals the library's bit for bit (tests compare it with pysz's decoder).
 *
 * The same file is compiled natively (the Rust codec) and to WebAssembly (the browser). */
#ifndef CVOL_SZ3_H
#define CVOL_SZ3_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Bytes a caller's message buffer should have. */
#define CVOL_SZ3_MESSAGE_BYTES 256

/* Decodes `stream` (`length` bytes, one whole SZ3 stream) of a brick `nx` × `ny` × `nz`
 * (x fastest) into `out` (nx·ny·nz floats). Returns 0, or -1 with a message in `message`
 * (CVOL_SZ3_MESSAGE_BYTES, NUL-terminated) saying what is wrong. */
int cvol_sz3_decode(const uint8_t* stream, size_t length, size_t nx, size_t ny, size_t nz, float* out, char* message);

/* The encoder (native builds only: SZ3's own compressor, cvol_sz3_encode.cpp). The most bytes a
 * brick's stream can take. */
size_t cvol_sz3_encode_bound(size_t nx, size_t ny, size_t nz);

/* Compresses a brick of finite floats (x fastest) with every value within `bound` into `out`
 * (at least cvol_sz3_encode_bound bytes). Returns the stream's bytes, or 0 with a message. */
size_t cvol_sz3_encode(const float* values, size_t nx, size_t ny, size_t nz, double bound, uint8_t* out, size_t capacity, char* message);

#ifdef __cplusplus
}
#endif

#endif
