// SPDX-License-Identifier: GPL-3.0-or-later
// The shipped spdlog sink (carta_volume/spdlog_sink.h) as CARTA installs it: the plugin's log
// arrives in spdlog's default logger, at its level, tagged with the plugin's target; the
// filter given to SetLogSink holds back what it excludes. Its own process: logging is set up
// once per process.

#include "carta_volume/spdlog_sink.h"

#include <gtest/gtest.h>
#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>

#include <memory>
#include <string>
#include <vector>

#include "carta_volume/plugin.h"
#include "recording_sink.h"

namespace {

using carta_volume_test::TestData;

TEST(SpdlogSink, ThePluginsLogArrivesInSpdlogAtItsLevel) {
    auto ring = std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(256);
    ring->set_pattern("%l|%v");
    auto logger = std::make_shared<spdlog::logger>("carta", ring);
    logger->set_level(spdlog::level::trace);
    spdlog::set_default_logger(logger);
    carta_volume::SetLogSink(std::make_shared<carta_volume::SpdlogSink>(), "info");

    // The service logs "service ready" at info as it starts; a refused request at info too.
    auto plugin = carta_volume::NewPlugin(carta_volume::DefaultPluginConfig(TestData()));
    auto sink = std::make_shared<carta_volume_test::RecordingSink>();
    auto session = plugin->OpenSession(sink);
    std::string bad = R"({"type": "NoSuchRequest", "request_id": 4})";
    session->OnMessage(rust::Slice<const uint8_t>(reinterpret_cast<const uint8_t*>(bad.data()), bad.size()), false);
    sink->WaitFor("\"Error\"");
    session->Close();

    bool ready = false, refused = false, debug = false;
    for (const std::string& line : ring->last_formatted()) {
        ready = ready || (line.rfind("info|[carta-volume protocol::service] ", 0) == 0 && line.find("service ready") != std::string::npos);
        refused =
            refused || (line.rfind("info|[carta-volume protocol::session] ", 0) == 0 && line.find("request refused") != std::string::npos);
        debug = debug || line.rfind("debug|", 0) == 0;
    }
    EXPECT_TRUE(ready) << "no info line from the service";
    EXPECT_TRUE(refused) << "no info line for the refused request";
    EXPECT_FALSE(debug) << "the \"info\" filter let a debug line through";
}

} // namespace
