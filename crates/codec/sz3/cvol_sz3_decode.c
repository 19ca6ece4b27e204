/* SPDX-License-Identifier: GPL-3.0-or-later */
/* SZ3's stream, read for carta-volume's configuration (cvol_sz3.h says which and why). The
 * layout, in reading order (little-endian unless said otherwise):
 *
 *   u32 magic 0xF342F310 · u32 data version (3.3.2) · u64 c · c bytes of data · the config:
 *   u8 its size · i8 N · u8 w · N dims of w bits (LSB first) · u64 voxels · u8 algorithm ·
 *   u8 bound mode · f64 bound(s) · u8 flags · u8 data type · i32 bins · i32 block · u8 pred
 *
 * The data is SZ3's zstd wrapper (u64 raw length, one zstd frame). ALGO_LOSSLESS: the raw
 * floats. ALGO_INTERP: the interpolation decomposition (u64 dims[3] · u32 block size · i32
 * interpolator · i32 direction · u64 anchor stride · f64 alpha · f64 beta), the linear
 * quantiser (u8 uid 2 · f64 bound · i32 radius · u64 k · k unpredictable floats), the Huffman
 * tree (i32 offset · i32 node count n, big-endian · i32 states/2, big-endian · u8 endianness ·
 * L[n] · R[n] · C[n] as i32 · t[n], L and R of 1, 2 or 4 bytes as n ≤ 256, ≤ 65536 or more),
 * u64 symbol count, u64 code bytes, the codes (most significant bit first).
 *
 * The arithmetic below is SZ3's (InterpolationDecomposition, Interpolators, LinearQuantizer):
 * the same operations in the same types and order, so the floats come out identical. */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cvol_sz3.h"
#include "zstd.h"

#define SZ3_MAGIC 0xF342F310u
#define SZ3_DATA_VERSION ((3u << 24) | (3u << 16) | (2u << 8))
#define ALGO_INTERP 2
#define ALGO_LOSSLESS 4
#define SZ_FLOAT 0
#define QUANTISER_UID 2

typedef struct {
    const uint8_t* at;
    size_t left;
    const char* part; /* what is being read, for messages */
} reader;

typedef struct {
    char* message;
    int failed;
} status;

static int fail(status* s, const char* format, ...) {
    if (!s->failed) {
        va_list args;
        va_start(args, format);
        vsnprintf(s->message, CVOL_SZ3_MESSAGE_BYTES, format, args);
        va_end(args);
        s->failed = 1;
    }
    return -1;
}

static int take(reader* r, status* s, void* into, size_t bytes, const char* field) {
    if (bytes > r->left)
        return fail(s, "SZ3 %s ends inside %s (%zu bytes needed, %zu left)", r->part, field, bytes, r->left);
    memcpy(into, r->at, bytes);
    r->at += bytes;
    r->left -= bytes;
    return 0;
}

/* The wasm and x86-64 builds are little-endian, as SZ3's streams are. */
static int take_u64(reader* r, status* s, uint64_t* v, const char* f) {
    return take(r, s, v, 8, f);
}
static int take_u32(reader* r, status* s, uint32_t* v, const char* f) {
    return take(r, s, v, 4, f);
}
static int take_i32(reader* r, status* s, int32_t* v, const char* f) {
    return take(r, s, v, 4, f);
}
static int take_u8(reader* r, status* s, uint8_t* v, const char* f) {
    return take(r, s, v, 1, f);
}
static int take_f64(reader* r, status* s, double* v, const char* f) {
    return take(r, s, v, 8, f);
}

static int take_be_i32(reader* r, status* s, int32_t* v, const char* field) {
    uint8_t b[4];
    if (take(r, s, b, 4, field))
        return -1;
    *v = (int32_t)(((uint32_t)b[0] << 24) | ((uint32_t)b[1] << 16) | ((uint32_t)b[2] << 8) | b[3]);
    return 0;
}

/* ---- the zstd wrapper ---- */

/* Inflates SZ3's zstd wrapper; `limit` bounds the raw length a stream may claim. */
static uint8_t* inflate(const uint8_t* data, size_t length, size_t limit, size_t* raw_length, status* s) {
    reader r = {data, length, "zstd wrapper"};
    uint64_t claimed = 0;
    if (take_u64(&r, s, &claimed, "its raw length"))
        return NULL;
    if (claimed > limit) {
        fail(s,
            "SZ3 zstd wrapper claims %llu raw bytes, more than a brick of this size can "
            "need (%zu)",
            (unsigned long long)claimed, limit);
        return NULL;
    }
    unsigned long long content = ZSTD_getFrameContentSize(r.at, r.left);
    if (content == ZSTD_CONTENTSIZE_ERROR) {
        fail(s, "SZ3 zstd wrapper: not a zstd frame");
        return NULL;
    }
    if (content != ZSTD_CONTENTSIZE_UNKNOWN && content != claimed) {
        fail(s, "SZ3 zstd wrapper claims %llu raw bytes, its frame %llu", (unsigned long long)claimed, content);
        return NULL;
    }
    uint8_t* raw = malloc(claimed ? (size_t)claimed : 1);
    if (!raw) {
        fail(s, "SZ3: out of memory for %llu raw bytes", (unsigned long long)claimed);
        return NULL;
    }
    size_t got = ZSTD_decompress(raw, (size_t)claimed, r.at, r.left);
    if (ZSTD_isError(got)) {
        fail(s, "SZ3 zstd wrapper: %s", ZSTD_getErrorName(got));
        free(raw);
        return NULL;
    }
    if (got != claimed) {
        fail(s, "SZ3 zstd wrapper inflates to %zu bytes, it claims %llu", got, (unsigned long long)claimed);
        free(raw);
        return NULL;
    }
    *raw_length = got;
    return raw;
}

/* ---- the Huffman tree ---- */

typedef struct {
    int32_t *left, *right; /* child node, or -1 */
    int64_t* symbol;       /* a leaf's quantisation index */
    uint8_t* leaf;
    uint32_t count;
} tree;

static void free_tree(tree* t) {
    free(t->left);
    free(t->right);
    free(t->symbol);
    free(t->leaf);
}

static uint32_t link_at(const uint8_t* bytes, size_t width, uint32_t i) {
    if (width == 1)
        return bytes[i];
    if (width == 2) {
        uint16_t v;
        memcpy(&v, bytes + 2 * (size_t)i, 2);
        return v;
    }
    uint32_t v;
    memcpy(&v, bytes + 4 * (size_t)i, 4);
    return v;
}

/* Reads SZ3's padded tree (HuffmanEncoder::load and unpad_tree) and checks it is one: links
 * inside the table, no node reached twice, every inner node with both children. */
static int read_tree(reader* r, status* s, size_t max_nodes, tree* t) {
    int32_t offset = 0, node_count = 0, half_states = 0;
    uint8_t endianness = 0;
    memset(t, 0, sizeof *t);
    if (take_i32(r, s, &offset, "the Huffman offset") || take_be_i32(r, s, &node_count, "the Huffman node count") ||
        take_be_i32(r, s, &half_states, "the Huffman state count") || take_u8(r, s, &endianness, "the Huffman tree"))
        return -1;
    if (node_count < 1 || (size_t)node_count > max_nodes)
        return fail(s, "SZ3 Huffman tree of %d nodes (1 to %zu for this brick)", node_count, max_nodes);
    if (endianness != 0)
        return fail(s, "SZ3 Huffman tree written big-endian (%u)", endianness);
    uint32_t n = (uint32_t)node_count;
    size_t width = n <= 256 ? 1 : (n <= 65536 ? 2 : 4);
    /* In 64 bits: size_t is 32 in WebAssembly. */
    if ((uint64_t)n * (2 * width + 5) > r->left)
        return fail(s, "SZ3 Huffman tree of %u nodes needs %llu bytes, %zu left", n, (unsigned long long)n * (2 * width + 5), r->left);
    const uint8_t *L = r->at, *R = L + n * width, *C = R + n * width, *leaf_bytes = C + 4 * (size_t)n;
    r->at += n * (2 * width + 5);
    r->left -= n * (2 * width + 5);

    t->count = n;
    t->left = malloc(n * sizeof *t->left);
    t->right = malloc(n * sizeof *t->right);
    t->symbol = malloc(n * sizeof *t->symbol);
    t->leaf = calloc(n, 1);
    uint32_t* stack = malloc(n * sizeof *stack);
    uint8_t* seen = calloc(n, 1);
    if (!t->left || !t->right || !t->symbol || !t->leaf || !stack || !seen) {
        free(stack);
        free(seen);
        return fail(s, "SZ3: out of memory for a Huffman tree of %u nodes", n);
    }
    for (uint32_t i = 0; i < n; i++) {
        int32_t c;
        memcpy(&c, C + 4 * (size_t)i, 4);
        t->symbol[i] = (int64_t)c + offset;
        t->left[i] = t->right[i] = -1;
    }
    /* SZ3 takes the root's kind from the table only when the links are bytes. */
    t->leaf[0] = width == 1 ? leaf_bytes[0] != 0 : 0;
    size_t depth = 0;
    stack[depth++] = 0;
    seen[0] = 1;
    int result = 0;
    while (depth && !result) {
        uint32_t node = stack[--depth];
        if (t->leaf[node])
            continue;
        uint32_t children[2] = {link_at(L, width, node), link_at(R, width, node)};
        for (int side = 0; side < 2; side++) {
            uint32_t child = children[side];
            if (child == 0 || child >= n) {
                result = fail(s, "SZ3 Huffman node %u has %s link %u (nodes 1 to %u)", node, side ? "right" : "left", child, n - 1);
                break;
            }
            if (seen[child]) {
                result = fail(s, "SZ3 Huffman node %u is linked twice", child);
                break;
            }
            seen[child] = 1;
            t->leaf[child] = leaf_bytes[child] != 0;
            (side ? t->right : t->left)[node] = (int32_t)child;
            stack[depth++] = child;
        }
    }
    free(stack);
    free(seen);
    return result;
}

/* HuffmanEncoder::decode: `count` symbols from the codes, most significant bit first. */
static int decode_symbols(reader* r, status* s, const tree* t, int64_t* out, size_t count) {
    uint64_t code_bytes = 0;
    if (take_u64(r, s, &code_bytes, "the code length"))
        return -1;
    if (code_bytes > r->left)
        return fail(s, "SZ3 Huffman codes claim %llu bytes, %zu left", (unsigned long long)code_bytes, r->left);
    const uint8_t* codes = r->at;
    r->at += code_bytes;
    r->left -= code_bytes;
    if (t->leaf[0]) { /* one symbol only: SZ3 writes no codes for it */
        for (size_t i = 0; i < count; i++)
            out[i] = t->symbol[0];
        return 0;
    }
    size_t bits = (size_t)code_bytes * 8, bit = 0;
    for (size_t produced = 0; produced < count; produced++) {
        int32_t node = 0;
        while (!t->leaf[node]) {
            if (bit >= bits)
                return fail(s, "SZ3 Huffman codes end after %zu of %zu symbols", produced, count);
            int one = (codes[bit >> 3] >> (7 - (bit & 7))) & 1;
            bit++;
            node = one ? t->right[node] : t->left[node];
        }
        out[produced] = t->symbol[node];
    }
    return 0;
}

/* ---- the interpolation decomposition ---- */

typedef struct {
    float* data;
    size_t num;
    size_t offsets[3]; /* element strides of the three axes, slowest first */
    const int64_t* quant;
    size_t quant_count, quant_next;
    const float* unpred;
    size_t unpred_count, unpred_next;
    double eb;
    int64_t radius;
    status* s;
} interp;

static float recover_unpred(interp* c) {
    if (c->unpred_next >= c->unpred_count) {
        fail(c->s, "SZ3 stream uses more than its %zu unpredictable values", c->unpred_count);
        return 0;
    }
    return c->unpred[c->unpred_next++];
}

/* LinearQuantizer::recover: (T) (pred + 2 · (q − radius) · eb), the sum in double. */
static float recover(interp* c, float pred) {
    if (c->quant_next >= c->quant_count) {
        fail(c->s, "SZ3 stream predicts more voxels than its %zu symbols", c->quant_count);
        return 0;
    }
    int64_t q = c->quant[c->quant_next++];
    if (q == 0)
        return recover_unpred(c);
    return (float)((double)pred + (double)(2 * (q - c->radius)) * c->eb);
}

/* The value `delta` strides from element `at`; never outside the brick. */
static float around(interp* c, size_t at, ptrdiff_t delta, size_t stride) {
    size_t step = (size_t)(delta < 0 ? -delta : delta) * stride;
    if (delta < 0 ? step > at : at + step >= c->num) {
        fail(c->s, "SZ3 interpolation reaches outside the brick");
        return 0;
    }
    return delta < 0 ? c->data[at - step] : c->data[at + step];
}

/* The predictions of InterpolationDecomposition's interpolation_1d_fastest_dim_first. */
enum prediction { P_PREVIOUS, P_LINEAR, P_LINEAR1_2, P_LINEAR1_3, P_QUAD1, P_QUAD2, P_CUBIC };

static float predict(interp* c, size_t at, size_t stride, enum prediction p) {
#define V(k) around(c, at, k, stride)
    switch (p) {
        case P_PREVIOUS:
            return V(-1);
        case P_LINEAR:
            return (V(-1) + V(1)) / 2;
        case P_LINEAR1_2:
            return (float)(-0.5 * V(-2) + 1.5 * V(-1));
        case P_LINEAR1_3:
            return (float)(-0.5 * V(-3) + 1.5 * V(-1));
        case P_QUAD1:
            return (3 * V(-1) + 6 * V(1) - V(3)) / 8;
        case P_QUAD2:
            return (-V(-3) + 6 * V(-1) + 3 * V(1)) / 8;
        case P_CUBIC:
            return (-V(-3) + 9 * V(-1) + 9 * V(1) - V(3)) / 16;
    }
#undef V
    return 0;
}

/* SZ3's foreach over begins ≤ index < ends in steps of strides, slowest axis outermost. */
static void sweep(interp* c, size_t offset, const size_t begins[3], const size_t ends[3], const size_t strides[3],
    const size_t dim_offsets[3], size_t stride, size_t n, size_t direction, int cubic) {
    for (size_t i = begins[0]; i < ends[0]; i += strides[0])
        for (size_t j = begins[1]; j < ends[1]; j += strides[1])
            for (size_t k = begins[2]; k < ends[2]; k += strides[2]) {
                if (c->s->failed)
                    return;
                size_t at = offset + i * dim_offsets[0] + j * dim_offsets[1] + k * dim_offsets[2];
                if (at >= c->num) {
                    fail(c->s, "SZ3 interpolation reaches outside the brick");
                    return;
                }
                size_t b = direction == 0 ? i : (direction == 1 ? j : k);
                enum prediction p;
                if (!cubic) {
                    if (b + 1 < n && b % 2 == 1)
                        p = P_LINEAR;
                    else
                        p = n < 3 ? P_PREVIOUS : P_LINEAR1_2;
                } else if (b >= 3) {
                    p = b + 3 < n ? P_CUBIC : (b + 1 < n ? P_QUAD2 : P_LINEAR1_3);
                } else {
                    p = b + 3 < n ? P_QUAD1 : (b + 1 < n ? P_LINEAR : P_PREVIOUS);
                }
                c->data[at] = recover(c, predict(c, at, stride, p));
            }
}

static void interpolate_1d(
    interp* c, const size_t begin_idx[3], const size_t end_idx[3], size_t direction, size_t strides[3], size_t math_stride, int cubic) {
    for (int i = 0; i < 3; i++)
        if (end_idx[i] < begin_idx[i])
            return;
    size_t n = (end_idx[direction] - begin_idx[direction]) / math_stride + 1;
    if (n <= 1)
        return;
    size_t offset = 0, begins[3], ends[3], dim_offsets[3];
    size_t stride = math_stride * c->offsets[direction];
    for (int i = 0; i < 3; i++) {
        begins[i] = 0;
        ends[i] = end_idx[i] - begin_idx[i] + 1;
        dim_offsets[i] = c->offsets[i];
        offset += c->offsets[i] * begin_idx[i];
    }
    dim_offsets[direction] = stride;
    strides[direction] = 2;
    if (!cubic) {
        begins[direction] = 1;
        ends[direction] = n - 1;
        sweep(c, offset, begins, ends, strides, dim_offsets, stride, n, direction, 0);
        if (n % 2 == 0) {
            begins[direction] = n - 1;
            ends[direction] = n;
            sweep(c, offset, begins, ends, strides, dim_offsets, stride, n, direction, 0);
        }
        return;
    }
    begins[direction] = 3;
    ends[direction] = n >= 3 ? n - 3 : 0;
    sweep(c, offset, begins, ends, strides, dim_offsets, stride, n, direction, 1);
    size_t boundaries[4], count = 0;
    boundaries[count++] = 1;
    if (n % 2 == 1 && n > 3)
        boundaries[count++] = n - 2;
    if (n % 2 == 0 && n > 4)
        boundaries[count++] = n - 3;
    if (n % 2 == 0 && n > 2)
        boundaries[count++] = n - 1;
    for (size_t b = 0; b < count; b++) {
        begins[direction] = boundaries[b];
        ends[direction] = boundaries[b] + 1;
        sweep(c, offset, begins, ends, strides, dim_offsets, stride, n, direction, 1);
    }
}

/* InterpolationDecomposition::interpolation for N = 3. */
static void interpolate_block(interp* c, const size_t begin[3], const size_t end[3], int cubic, int direction, size_t stride) {
    static const int sequences[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
    const int* dims = sequences[direction];
    size_t strides[3], begin_idx[3], end_idx[3];
    size_t stride2x = stride * 2;
    for (int i = 0; i < 3; i++) {
        begin_idx[i] = begin[i];
        end_idx[i] = end[i];
    }
    strides[dims[0]] = 1;
    for (int i = 1; i < 3; i++) {
        begin_idx[dims[i]] = begin[dims[i]] ? begin[dims[i]] + stride2x : 0;
        strides[dims[i]] = stride2x;
    }
    interpolate_1d(c, begin_idx, end_idx, (size_t)dims[0], strides, stride, cubic);
    for (int i = 1; i < 3; i++) {
        begin_idx[dims[i]] = begin[dims[i]];
        begin_idx[dims[i - 1]] = begin[dims[i - 1]] ? begin[dims[i - 1]] + stride : 0;
        strides[dims[i - 1]] = stride;
        interpolate_1d(c, begin_idx, end_idx, (size_t)dims[i], strides, stride, cubic);
    }
}

static int ceil_log2(size_t v) {
    int bits = 0;
    while (((size_t)1 << bits) < v)
        bits++;
    return bits;
}

static int decode_interp(const uint8_t* raw, size_t raw_length, const size_t dims[3], float* out, status* s) {
    reader r = {raw, raw_length, "interpolation data"};
    /* Zeroed: the compiler cannot see that every read follows a successful take. */
    uint64_t stored_dims[3] = {0}, anchor_stride = 0, unpred_count = 0, symbol_count = 0;
    uint32_t block_size = 0;
    int32_t interpolator = 0, direction = 0, radius = 0;
    double alpha = 0, beta = 0, eb = 0;
    uint8_t uid = 0;
    size_t num = dims[0] * dims[1] * dims[2];
    if (take(&r, s, stored_dims, sizeof stored_dims, "its dimensions") || take_u32(&r, s, &block_size, "its block size") ||
        take_i32(&r, s, &interpolator, "its interpolator") || take_i32(&r, s, &direction, "its direction") ||
        take_u64(&r, s, &anchor_stride, "its anchor stride") || take_f64(&r, s, &alpha, "its alpha") || take_f64(&r, s, &beta, "its beta"))
        return -1;
    for (int i = 0; i < 3; i++)
        if (stored_dims[i] != dims[i])
            return fail(s,
                "SZ3 interpolation data is for %llu×%llu×%llu, the brick is "
                "%zu×%zu×%zu (slowest first)",
                (unsigned long long)stored_dims[0], (unsigned long long)stored_dims[1], (unsigned long long)stored_dims[2], dims[0],
                dims[1], dims[2]);
    if (block_size < 2 || block_size > 4096 || block_size % 2)
        return fail(s, "SZ3 interpolation block size %u (an even number up to 4096)", block_size);
    if (interpolator != 0 && interpolator != 1)
        return fail(s, "SZ3 interpolator %d (0 linear, 1 cubic)", interpolator);
    if (direction < 0 || direction >= 6)
        return fail(s, "SZ3 interpolation direction %d (0 to 5)", direction);
    if (anchor_stride > 4096 || (anchor_stride & (anchor_stride - 1)))
        return fail(s, "SZ3 anchor stride %llu (0 or a power of two up to 4096)", (unsigned long long)anchor_stride);
    if (!isfinite(alpha) || !isfinite(beta))
        return fail(s, "SZ3 interpolation error-bound factors are not finite");
    r.part = "quantiser";
    if (take_u8(&r, s, &uid, "its kind") || take_f64(&r, s, &eb, "its error bound") || take_i32(&r, s, &radius, "its radius") ||
        take_u64(&r, s, &unpred_count, "its unpredictable count"))
        return -1;
    if (uid != QUANTISER_UID)
        return fail(s, "SZ3 quantiser kind %u (this decoder reads the linear one, %d)", uid, QUANTISER_UID);
    if (!(eb > 0) || !isfinite(eb))
        return fail(s, "SZ3 quantiser error bound %g", eb);
    if (radius < 1 || radius > (1 << 30))
        return fail(s, "SZ3 quantiser radius %d", radius);
    if (unpred_count > num || unpred_count * 4 > r.left)
        return fail(s,
            "SZ3 quantiser claims %llu unpredictable values (%zu voxels, %zu bytes "
            "left)",
            (unsigned long long)unpred_count, num, r.left);
    float* unpred = malloc(unpred_count ? (size_t)unpred_count * 4 : 1);
    int64_t* quant = malloc(num * sizeof *quant);
    tree t;
    memset(&t, 0, sizeof t);
    int result = -1;
    if (!unpred || !quant) {
        fail(s, "SZ3: out of memory for a brick of %zu voxels", num);
        goto done;
    }
    take(&r, s, unpred, (size_t)unpred_count * 4, "its unpredictable values");
    r.part = "Huffman tree";
    /* A full binary tree over at most 2·radius + 1 symbols. */
    if (read_tree(&r, s, 4 * (size_t)radius + 2, &t))
        goto done;
    r.part = "Huffman codes";
    if (take_u64(&r, s, &symbol_count, "the symbol count"))
        goto done;
    if (symbol_count != num) {
        fail(s, "SZ3 stream holds %llu symbols for %zu voxels", (unsigned long long)symbol_count, num);
        goto done;
    }
    if (decode_symbols(&r, s, &t, quant, num))
        goto done;
    if (r.left) {
        fail(s, "SZ3 interpolation data has %zu bytes past its codes", r.left);
        goto done;
    }

    interp c = {out, num, {dims[1] * dims[2], dims[2], 1}, quant, num, 0, unpred, (size_t)unpred_count, 0, eb, radius, s};
    int levels = 0, use_anchor = 0;
    for (int i = 0; i < 3; i++) {
        if (levels < ceil_log2(dims[i]))
            levels = ceil_log2(dims[i]);
        if (dims[i] > anchor_stride)
            use_anchor = 1;
    }
    if (!use_anchor)
        anchor_stride = 0;
    if (anchor_stride > 0) {
        int anchor_levels = ceil_log2((size_t)anchor_stride) + 1;
        if (anchor_levels <= levels)
            levels = anchor_levels;
    }
    if (anchor_stride == 0) {
        out[0] = recover(&c, 0.0f);
    } else {
        for (size_t i = 0; i < dims[0]; i += anchor_stride)
            for (size_t j = 0; j < dims[1]; j += anchor_stride)
                for (size_t k = 0; k < dims[2]; k += anchor_stride) {
                    out[i * c.offsets[0] + j * c.offsets[1] + k] = recover_unpred(&c);
                    c.quant_next++;
                }
        levels--;
    }
    for (int level = levels; level > 0 && level <= levels && !s->failed; level--) {
        if (alpha < 0) {
            c.eb = level >= 3 ? eb * 0.5 : eb;
        } else if (alpha >= 1) {
            double ratio = pow(alpha, level - 1);
            if (ratio > beta)
                ratio = beta;
            c.eb = eb / ratio;
        }
        size_t stride = (size_t)1 << (level - 1);
        size_t block = (size_t)block_size * stride;
        for (size_t i = 0; i < dims[0] && !s->failed; i += block)
            for (size_t j = 0; j < dims[1] && !s->failed; j += block)
                for (size_t k = 0; k < dims[2] && !s->failed; k += block) {
                    size_t begin[3] = {i, j, k}, end[3];
                    for (int a = 0; a < 3; a++) {
                        end[a] = begin[a] + block;
                        if (end[a] > dims[a] - 1)
                            end[a] = dims[a] - 1;
                    }
                    interpolate_block(&c, begin, end, interpolator, direction, stride);
                }
    }
    if (s->failed)
        goto done;
    if (c.quant_next != num) {
        fail(s, "SZ3 stream's %zu symbols cover %zu voxels", num, c.quant_next);
        goto done;
    }
    if (c.unpred_next != c.unpred_count) {
        fail(s, "SZ3 stream holds %zu unpredictable values and uses %zu", c.unpred_count, c.unpred_next);
        goto done;
    }
    result = 0;
done:
    free_tree(&t);
    free(unpred);
    free(quant);
    return result;
}

/* ---- the whole stream ---- */

int cvol_sz3_decode(const uint8_t* stream, size_t length, size_t nx, size_t ny, size_t nz, float* out, char* message) {
    status st = {message, 0};
    status* s = &st;
    message[0] = 0;
    size_t dims[3] = {nz, ny, nx};
    /* The codec's largest brick (MAX_VOXELS): every size below then fits 32 bits. */
    const size_t most = (size_t)1 << 24;
    if (!nx || !ny || !nz || nx > most || ny > most || nz > most || nx * ny > most / nz)
        return fail(s, "brick %zu×%zu×%zu is empty or larger than 256³ voxels", nx, ny, nz);
    size_t num = nx * ny * nz;
    reader r = {stream, length, "stream"};
    uint32_t magic = 0, version = 0;
    uint64_t data_bytes = 0;
    if (take_u32(&r, s, &magic, "its magic number") || take_u32(&r, s, &version, "its data version") ||
        take_u64(&r, s, &data_bytes, "its data length"))
        return -1;
    if (magic != SZ3_MAGIC)
        return fail(s, "not an SZ3 stream (magic %08x)", magic);
    if (version != SZ3_DATA_VERSION)
        return fail(
            s, "SZ3 data version %u.%u.%u (this decoder reads 3.3.2)", version >> 24, (version >> 16) & 0xff, (version >> 8) & 0xff);
    if (data_bytes > r.left)
        return fail(s, "SZ3 stream claims %llu data bytes, %zu left", (unsigned long long)data_bytes, r.left);
    const uint8_t* data = r.at;
    reader conf = {r.at + data_bytes, r.left - (size_t)data_bytes, "config"};
    uint8_t conf_size = 0, n_dims = 0, width = 0, algorithm = 0, bound_mode = 0, flags = 0;
    uint8_t data_type = 0, pred_dim = 0;
    uint64_t voxels = 0;
    int32_t bins = 0, block = 0;
    double bound = 0;
    if (take_u8(&conf, s, &conf_size, "its size"))
        return -1;
    if ((size_t)conf_size != conf.left + 1)
        return fail(s, "SZ3 config is %zu bytes, it says %u", conf.left + 1, conf_size);
    if (take_u8(&conf, s, &n_dims, "its dimension count") || take_u8(&conf, s, &width, "its dimension width"))
        return -1;
    if (n_dims != 3)
        return fail(s, "SZ3 stream of %u dimensions (a brick has 3)", n_dims);
    if (width > 63)
        return fail(s, "SZ3 dimension width %u bits", width);
    uint8_t packed[24] = {0};
    size_t packed_bytes = (3 * (size_t)width + 7) / 8;
    if (take(&conf, s, packed, packed_bytes, "its dimensions"))
        return -1;
    for (int i = 0; i < 3; i++) {
        uint64_t v = 0;
        for (int b = 0; b < width; b++) {
            size_t bit = (size_t)i * width + b;
            v |= (uint64_t)((packed[bit / 8] >> (bit % 8)) & 1) << b;
        }
        if (v != dims[i])
            return fail(s, "SZ3 stream is for a %s of %llu, the brick has %zu", i == 0 ? "z" : (i == 1 ? "y" : "x"), (unsigned long long)v,
                dims[i]);
    }
    if (take_u64(&conf, s, &voxels, "its voxel count") || take_u8(&conf, s, &algorithm, "its algorithm") ||
        take_u8(&conf, s, &bound_mode, "its bound mode"))
        return -1;
    if (voxels != num)
        return fail(s, "SZ3 stream of %llu voxels, the brick has %zu", (unsigned long long)voxels, num);
    /* EB_ABS, EB_REL, EB_PSNR, EB_L2NORM carry one bound, the two combined modes two. */
    if (bound_mode > 5)
        return fail(s, "SZ3 error-bound mode %u", bound_mode);
    for (int i = 0; i < (bound_mode >= 4 ? 2 : 1); i++)
        if (take_f64(&conf, s, &bound, "its error bound"))
            return -1;
    if (take_u8(&conf, s, &flags, "its flags") || take_u8(&conf, s, &data_type, "its data type") ||
        take_i32(&conf, s, &bins, "its bin count") || take_i32(&conf, s, &block, "its block size") ||
        take_u8(&conf, s, &pred_dim, "its prediction dimension"))
        return -1;
    if (conf.left)
        return fail(s, "SZ3 config has %zu bytes past its fields", conf.left);
    if (data_type != SZ_FLOAT)
        return fail(s, "SZ3 data type %u (a brick is float32, 0)", data_type);
    if (flags & 0x08)
        return fail(s, "SZ3 stream written by its OpenMP compressor");

    size_t raw_length = 0;
    if (algorithm == ALGO_LOSSLESS) {
        uint8_t* raw = inflate(data, (size_t)data_bytes, num * 4, &raw_length, s);
        if (!raw)
            return -1;
        if (raw_length != num * 4) {
            free(raw);
            return fail(s, "SZ3 lossless data of %zu bytes for %zu voxels", raw_length, num);
        }
        memcpy(out, raw, num * 4);
        free(raw);
        return 0;
    }
    if (algorithm != ALGO_INTERP)
        return fail(s, "SZ3 algorithm %u (this decoder reads interpolation, 2, and lossless, 4)", algorithm);
    /* Header, every voxel unpredictable, a tree over every state and codes of up to 64 bits. */
    size_t limit = 4096 + num * 4 + (4 * (size_t)(1 << 16) + 2) * 13 + num * 8;
    uint8_t* raw = inflate(data, (size_t)data_bytes, limit, &raw_length, s);
    if (!raw)
        return -1;
    memset(out, 0, num * sizeof *out);
    int result = decode_interp(raw, raw_length, dims, out, s);
    free(raw);
    return result;
}
