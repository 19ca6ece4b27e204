// SPDX-License-Identifier: GPL-3.0-or-later
// A host that links the system libzfp and libhdf5 itself, as CARTA's backend does, and the
// plugin. The plugin carries its own ZFP with every internal symbol local, so the host's ZFP
// calls reach the system library; it uses the system libhdf5 (a thread-safe build) for its HDF5,
// so both share one copy, and both can read HDF5 at the same time.

#include <dlfcn.h>
#include <gtest/gtest.h>
#include <hdf5.h>
#include <zfp.h>

#include <atomic>
#include <cmath>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "carta_volume/plugin.h"
#include "recording_sink.h"

namespace {

using carta_volume_test::Bytes;
using carta_volume_test::RecordingSink;
using carta_volume_test::TestData;

// The shared object a function's code lives in.
std::string LibraryOf(void* function) {
    Dl_info info{};
    if (!dladdr(function, &info) || !info.dli_fname) {
        return "";
    }
    return info.dli_fname;
}

TEST(Coexistence, TheHostsZfpIsTheSystemLibrary) {
    EXPECT_EQ(zfp_library_version, static_cast<unsigned>(ZFP_VERSION)) << "the header and the library linked differ";
    std::string library = LibraryOf(reinterpret_cast<void*>(&zfp_stream_open));
    EXPECT_NE(library.find("libzfp"), std::string::npos) << "zfp_stream_open resolved to " << library;

    // A round trip through the system library, fixed accuracy.
    std::vector<float> values(16 * 16 * 16);
    for (size_t i = 0; i < values.size(); ++i) {
        values[i] = std::sin(0.01f * static_cast<float>(i));
    }
    zfp_field* field = zfp_field_3d(values.data(), zfp_type_float, 16, 16, 16);
    zfp_stream* stream = zfp_stream_open(nullptr);
    zfp_stream_set_accuracy(stream, 1e-3);
    std::vector<unsigned char> buffer(zfp_stream_maximum_size(stream, field));
    bitstream* bits = stream_open(buffer.data(), buffer.size());
    zfp_stream_set_bit_stream(stream, bits);
    size_t compressed = zfp_compress(stream, field);
    ASSERT_GT(compressed, 0u);
    std::vector<float> decoded(values.size());
    zfp_field* out = zfp_field_3d(decoded.data(), zfp_type_float, 16, 16, 16);
    zfp_stream_rewind(stream);
    ASSERT_GT(zfp_decompress(stream, out), 0u);
    for (size_t i = 0; i < values.size(); ++i) {
        ASSERT_NEAR(decoded[i], values[i], 1e-3);
    }
    zfp_field_free(field);
    zfp_field_free(out);
    zfp_stream_close(stream);
    stream_close(bits);
}

TEST(Coexistence, HostAndPluginReadHdf5AtOnce) {
    unsigned major = 0, minor = 0, release = 0;
    ASSERT_GE(H5get_libversion(&major, &minor, &release), 0);
    EXPECT_EQ(major, static_cast<unsigned>(H5_VERS_MAJOR));
    EXPECT_EQ(minor, static_cast<unsigned>(H5_VERS_MINOR));
    hbool_t thread_safe = 0;
    H5is_library_threadsafe(&thread_safe);
    EXPECT_TRUE(thread_safe) << "two users of one libhdf5 in one process need its thread-safe build";

    std::string cube = TestData() + "/sub/galaxy.hdf5";
    // The host keeps reading the file through the system library while the plugin streams it.
    std::atomic<bool> plugin_done{false};
    std::atomic<int> host_reads{0};
    std::thread host([&] {
        while (!plugin_done) {
            hid_t file = H5Fopen(cube.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
            ASSERT_GE(file, 0) << "the host could not open " << cube;
            hid_t dataset = H5Dopen2(file, "/0/DATA", H5P_DEFAULT);
            ASSERT_GE(dataset, 0);
            hid_t space = H5Dget_space(dataset);
            hsize_t dims[3];
            ASSERT_EQ(H5Sget_simple_extent_ndims(space), 3);
            H5Sget_simple_extent_dims(space, dims, nullptr);
            EXPECT_EQ(dims[0], 75u);
            EXPECT_EQ(dims[1], 141u);
            EXPECT_EQ(dims[2], 150u);
            H5Sclose(space);
            H5Dclose(dataset);
            H5Fclose(file);
            ++host_reads;
        }
    });

    auto config = carta_volume::DefaultPluginConfig(TestData());
    config.worker_threads = 2;
    config.list_on_connect = true;
    auto plugin = carta_volume::NewPlugin(config);
    auto sink = std::make_shared<RecordingSink>();
    auto session = plugin->OpenSession(sink);
    sink->WaitFor("\"type\":\"FileList\"");
    std::string select = R"({"type": "FileSelect", "file": "sub/galaxy.hdf5"})";
    session->OnMessage(Bytes(select), false);
    auto description = sink->WaitFor("\"type\":\"BigFileDimensions\"").bytes;
    EXPECT_NE(description.find("\"dimensions\":[150,141,75]"), std::string::npos) << description;
    std::string volume = R"({"type": "Volume", "level": {"xy": 1, "z": 1}, "binary": true})";
    session->OnMessage(Bytes(volume), false);
    auto done = sink->WaitFor("\"type\":\"VolumeDone\"").bytes;
    plugin_done = true;
    host.join();
    // 150×141×75 in 64³ bricks: 3×3×2.
    EXPECT_NE(done.find("\"bricks\":18"), std::string::npos) << done;
    EXPECT_EQ(sink->CountContaining("CVOL"), 18u);
    EXPECT_GT(host_reads.load(), 0);
    session->Close();
}

} // namespace
