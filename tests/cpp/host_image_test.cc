// SPDX-License-Identifier: GPL-3.0-or-later
// A C++ host hands the plugin an image it opened (as CARTA's OPEN_FILE would) and the plugin
// serves it by file id: described, streamed and drawn from the host's reads; a read that throws
// is an Error naming the id and the host's reason; after ReleaseImage nothing reads it.

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "carta_volume/plugin.h"
#include "recording_sink.h"

namespace {

using carta_volume_test::Bytes;
using carta_volume_test::Recorded;
using carta_volume_test::TestData;

// A 40×30×20 cube held in memory: a Gaussian source over a ramp, its first column blank.
class MemoryImage : public carta_volume::HostImage {
public:
    MemoryImage() : _values(kX * kY * kZ) {
        for (uint64_t z = 0; z < kZ; ++z) {
            for (uint64_t y = 0; y < kY; ++y) {
                for (uint64_t x = 0; x < kX; ++x) {
                    double r2 = std::pow(x - 20.0, 2) + std::pow(y - 15.0, 2) + std::pow(z - 10.0, 2);
                    float value = float(5.0 * std::exp(-r2 / 18.0) + 0.01 * z);
                    _values[(z * kY + y) * kX + x] = x == 0 ? NAN : value;
                }
            }
        }
    }

    rust::String Name() const override {
        return "moment_zero.image";
    }
    carta_volume::ImageShape Shape() const override {
        return {kX, kY, kZ};
    }
    rust::Vec<carta_volume::HeaderEntry> Header() const override {
        rust::Vec<carta_volume::HeaderEntry> header;
        header.push_back({"BUNIT", "'Jy/beam'"});
        header.push_back({"CTYPE3", "'FREQ'"});
        header.push_back({"CRVAL3", "1.42040575E+09"});
        return header;
    }
    void Read(const carta_volume::ImageRegion& region, rust::Slice<float> out) const override {
        reads++;
        if (failing) {
            throw std::runtime_error("casacore: the image's table is locked");
        }
        size_t next = 0;
        for (uint64_t z = region.z0; z < region.z1; ++z) {
            for (uint64_t y = region.y0; y < region.y1; ++y) {
                for (uint64_t x = region.x0; x < region.x1; ++x) {
                    out[next++] = _values[(z * kY + y) * kX + x];
                }
            }
        }
        if (next != out.size()) {
            throw std::logic_error("the region and the slice disagree");
        }
    }

    static constexpr uint64_t kX = 40, kY = 30, kZ = 20;
    mutable std::atomic<int> reads{0};
    std::atomic<bool> failing{false};

private:
    std::vector<float> _values;
};

rust::Box<carta_volume::Plugin> NewTestPlugin() {
    auto config = carta_volume::DefaultPluginConfig(TestData());
    config.worker_threads = 2;
    config.renderer = "cpu";
    return carta_volume::NewPlugin(config);
}

TEST(HostImage, ServedByItsFileId) {
    auto plugin = NewTestPlugin();
    Recorded recorded(*plugin);
    auto image = std::make_shared<MemoryImage>();
    recorded.session->RegisterImage(4, image);
    recorded.session->OnMessage(Bytes(R"({"type": "FileSelect", "file_id": 4, "request_id": 1})"), false);
    auto dimensions = recorded.sink->WaitFor("\"type\":\"BigFileDimensions\"").bytes;
    EXPECT_NE(dimensions.find("\"file_id\":4"), std::string::npos) << dimensions;
    EXPECT_NE(dimensions.find("\"format\":\"host\""), std::string::npos) << dimensions;
    EXPECT_NE(dimensions.find("\"dimensions\":[40,30,20]"), std::string::npos) << dimensions;
    EXPECT_NE(dimensions.find("\"nan_count\":600"), std::string::npos) << "one blank column of 30×20";
    EXPECT_NE(dimensions.find("Jy/beam"), std::string::npos) << dimensions;

    recorded.session->OnMessage(Bytes(R"({"type": "Volume", "file_id": 4, "level": {"xy": 1, "z": 1}, "request_id": 2})"), false);
    auto done = recorded.sink->WaitFor("\"type\":\"VolumeDone\"").bytes;
    EXPECT_NE(done.find("\"request_id\":2"), std::string::npos) << done;
    recorded.session->OnMessage(Bytes(R"({"type": "Image", "file_id": 4, "request_id": 3, "width": 64,
        "height": 48, "format": "png", "camera": {"position": [19.5, -120, 9.5], "focal_point": [19.5, 14.5, 9.5],
        "view_up": [0, 0, 1], "view_angle": 30}, "transfer_function": {"colors": [[0, 1, 1, 1]],
        "opacity": [[0, 0], [5, 1]]}})"),
        false);
    auto still = recorded.sink->WaitFor("\"type\":\"Image\"").bytes;
    EXPECT_NE(still.find("\"request_id\":3"), std::string::npos) << still.substr(0, 200);
    EXPECT_GT(image->reads.load(), 0);

    // Closed: refused by id, never read again.
    EXPECT_TRUE(recorded.session->ReleaseImage(4));
    EXPECT_FALSE(recorded.session->ReleaseImage(4));
    int reads = image->reads.load();
    recorded.session->OnMessage(Bytes(R"({"type": "Volume", "file_id": 4, "level": {"xy": 1, "z": 1}})"), false);
    auto refused = recorded.sink->WaitFor("\"code\":\"unknown_file\"").bytes;
    EXPECT_NE(refused.find("file_id 4"), std::string::npos) << refused;
    EXPECT_EQ(image->reads.load(), reads);
    recorded.session->Close();
}

TEST(HostImage, AThrowingReadIsAnErrorNamingTheIdAndTheReason) {
    auto plugin = NewTestPlugin();
    Recorded recorded(*plugin);
    auto image = std::make_shared<MemoryImage>();
    image->failing = true;
    recorded.session->RegisterImage(7, image);
    recorded.session->OnMessage(Bytes(R"({"type": "FileSelect", "file_id": 7})"), false);
    auto error = recorded.sink->WaitFor("\"type\":\"Error\"").bytes;
    EXPECT_NE(error.find("file_id 7"), std::string::npos) << error;
    EXPECT_NE(error.find("table is locked"), std::string::npos) << error;
    // The session goes on.
    recorded.session->OnMessage(Bytes(R"({"type": "FileList", "request_id": 5})"), false);
    recorded.sink->WaitFor("\"request_id\":5");
    recorded.session->Close();
}

TEST(HostImage, BadRegistrationsAreExceptions) {
    auto plugin = NewTestPlugin();
    Recorded recorded(*plugin);
    EXPECT_THROW(recorded.session->RegisterImage(-1, std::make_shared<MemoryImage>()), rust::Error);
    EXPECT_THROW(recorded.session->RegisterImage(1, nullptr), rust::Error);
    class Empty : public MemoryImage {
        carta_volume::ImageShape Shape() const override {
            return {40, 0, 20};
        }
    };
    try {
        recorded.session->RegisterImage(2, std::make_shared<Empty>());
        FAIL() << "an image with an empty axis was registered";
    } catch (const rust::Error& error) {
        EXPECT_NE(std::string(error.what()).find("file_id 2"), std::string::npos) << error.what();
    }
    recorded.session->Close();
}

} // namespace
