// SPDX-License-Identifier: GPL-3.0-or-later
// SZ3's compressor for carta-volume's one configuration: float32, three dimensions, absolute
// error bound, the interpolation predictor. Compiled from the SZ3 headers the sz3-sys package
// bundles, instantiating only this (the sz3 crate's build instantiates every type, dimension
// and algorithm in one translation unit: minutes and gigabytes of compiler for what we use).
//
// The stream is SZ3_compress's, byte for byte in layout: magic, data version, data length, the
// data SZ3's dispatcher makes (interpolation, or its lossless fallback where that is smaller),
// the configuration. Any SZ3 3.3 decoder reads it (tests decode it with pysz).
#include <cstring>
#include <exception>
#include <vector>

#include "SZ3/api/impl/SZImpl.hpp"
#include "SZ3/version.hpp"
#include "cvol_sz3.h"

namespace {

SZ3::Config brick_config(size_t nx, size_t ny, size_t nz, double bound) {
    // Slowest axis first, and always three: SZ3's constructor drops extents of 1, which would
    // give edge bricks a 2-D or 1-D stream (another predictor layout for every decoder).
    SZ3::Config conf(nz, ny, nx);
    conf.N = 3;
    conf.dims = {nz, ny, nx};
    conf.num = nx * ny * nz;
    conf.predDim = 3;
    conf.blockSize = 6;
    conf.cmprAlgo = SZ3::ALGO_INTERP;
    conf.errorBoundMode = SZ3::EB_ABS;
    conf.absErrorBound = bound;
    conf.openmp = false;
    return conf;
}

} // namespace

extern "C" size_t cvol_sz3_encode_bound(size_t nx, size_t ny, size_t nz) {
    return SZ3::SZ_compress_size_bound<float>(brick_config(nx, ny, nz, 1.0));
}

extern "C" size_t cvol_sz3_encode(
    const float* values, size_t nx, size_t ny, size_t nz, double bound, uint8_t* out, size_t capacity, char* message) {
    message[0] = 0;
    try {
        SZ3::Config conf = brick_config(nx, ny, nz, bound);
        if (capacity < SZ3::SZ_compress_size_bound<float>(conf)) {
            std::snprintf(message, CVOL_SZ3_MESSAGE_BYTES, "SZ3 output buffer too small");
            return 0;
        }
        SZ3::uchar* at = out;
        SZ3::write(conf.sz3MagicNumber, at);
        SZ3::write(conf.sz3DataVer, at);
        SZ3::uchar* length_at = at;
        at += 8;
        size_t data_capacity = capacity - 16 - conf.size_est() * 2;
        uint64_t data_bytes = SZ3::SZ_compress_dispatcher<float, 3>(conf, values, at, data_capacity);
        SZ3::write(data_bytes, length_at);
        at += data_bytes;
        size_t conf_bytes = conf.save(at);
        return 16 + data_bytes + conf_bytes;
    } catch (const std::exception& error) {
        std::snprintf(message, CVOL_SZ3_MESSAGE_BYTES, "SZ3 compression failed: %s", error.what());
    } catch (...) {
        std::snprintf(message, CVOL_SZ3_MESSAGE_BYTES, "SZ3 compression failed");
    }
    return 0;
}
