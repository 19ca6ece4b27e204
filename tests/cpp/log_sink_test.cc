// SPDX-License-Identifier: GPL-3.0-or-later
// A host that routes the plugin's log into its own logger (as CARTA would into spdlog): every
// event arrives through LogSink::Log with its level, target and text, without colour codes, and
// a logger that throws does not stop the plugin.

#include <gtest/gtest.h>

#include <chrono>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "carta_volume/plugin.h"
#include "carta_volume/sink.h"
#include "recording_sink.h"

namespace {

using namespace std::chrono_literals;
using carta_volume_test::Bytes;
using carta_volume_test::RecordingSink;
using carta_volume_test::TestData;

struct Entry {
    uint8_t level;
    std::string target;
    std::string message;
};

class RecordingLog : public carta_volume::LogSink {
public:
    void Log(uint8_t level, rust::Str target, rust::Str message) const override {
        std::lock_guard<std::mutex> guard(_mutex);
        _entries.push_back({level, std::string(target), std::string(message)});
        if (std::string(message).find("throw from the logger") != std::string::npos) {
            throw std::runtime_error("the host's logger failed");
        }
    }

    std::vector<Entry> Entries() const {
        std::lock_guard<std::mutex> guard(_mutex);
        return _entries;
    }

    bool Has(uint8_t level, const std::string& target_prefix, const std::string& text) const {
        for (const auto& entry : Entries()) {
            if (entry.level == level && entry.target.rfind(target_prefix, 0) == 0 && entry.message.find(text) != std::string::npos) {
                return true;
            }
        }
        return false;
    }

private:
    mutable std::mutex _mutex;
    mutable std::vector<Entry> _entries;
};

TEST(LogSink, ThePluginsLogReachesTheHostsLogger) {
    EXPECT_THROW(carta_volume::SetLogSink(nullptr, "info"), rust::Error);
    auto log = std::make_shared<RecordingLog>();
    EXPECT_THROW(carta_volume::SetLogSink(log, "not a [filter"), rust::Error);
    carta_volume::SetLogSink(log, "info");
    EXPECT_THROW(carta_volume::SetLogSink(log, "info"), rust::Error) << "set up once per process";

    auto config = carta_volume::DefaultPluginConfig(TestData());
    config.worker_threads = 2;
    auto plugin = carta_volume::NewPlugin(config);
    auto sink = std::make_shared<RecordingSink>();
    auto session = plugin->OpenSession(sink);
    session->OnMessage(Bytes(R"({"type": "FileSelect", "file": "throw from the logger.fits"})"), false);
    sink->WaitFor("\"type\":\"Error\"");
    session->OnMessage(Bytes(R"({"type": "FileSelect", "file": "no-such.fits", "request_id": 4})"), false);
    sink->WaitFor("\"request_id\":4");
    session->Close();

    EXPECT_TRUE(log->Has(2, "protocol", "service ready")) << "info from the service's start";
    EXPECT_FALSE(log->Has(2, "protocol", "session opened")) << "a connection is not news at info";
    EXPECT_TRUE(log->Has(2, "protocol", "request refused")) << "with its fields";
    EXPECT_TRUE(log->Has(2, "protocol", "no-such.fits")) << "fields appended as key=value";
    EXPECT_TRUE(log->Has(2, "protocol", "request refused session=")) << "the event's text, then its fields";
    EXPECT_TRUE(log->Has(2, "protocol", " reason=")) << "the refusal's reason is a field of its own";
    for (const auto& entry : log->Entries()) {
        EXPECT_EQ(entry.message.find('\x1b'), std::string::npos) << "colour codes in: " << entry.message;
        EXPECT_LE(entry.level, 2) << "filtered at info: " << entry.message;
    }
}

} // namespace
