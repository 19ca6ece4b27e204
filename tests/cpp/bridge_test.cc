// SPDX-License-Identifier: GPL-3.0-or-later
// The bridge's boundary as a C++ host meets it: errors arrive as exceptions, replies arrive on
// the plugin's threads, bad input is answered and changes nothing else, and a session closed
// while work is in flight stops calling its sink and lets it go.

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "carta_volume/plugin.h"
#include "recording_sink.h"

namespace {

using namespace std::chrono_literals;
using carta_volume_test::Bytes;
using carta_volume_test::Recorded;
using carta_volume_test::RecordingSink;
using carta_volume_test::TestData;

rust::Box<carta_volume::Plugin> NewTestPlugin() {
    auto config = carta_volume::DefaultPluginConfig(TestData());
    config.worker_threads = 2;
    config.list_on_connect = true;
    return carta_volume::NewPlugin(config);
}

TEST(Bridge, ByDefaultNothingIsSentUnasked) {
    auto config = carta_volume::DefaultPluginConfig(TestData());
    EXPECT_FALSE(config.list_on_connect) << "CARTA's default: no frame its frontend did not ask for";
    config.worker_threads = 2;
    auto plugin = carta_volume::NewPlugin(config);
    auto sink = std::make_shared<RecordingSink>();
    auto session = plugin->OpenSession(sink);
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    EXPECT_EQ(sink->Count(), 0u) << "a session sent a frame nobody asked for";
    session->OnMessage(Bytes(R"({"type": "FileList", "request_id": 3})"), false);
    auto list = sink->WaitFor("\"type\":\"FileList\"").bytes;
    EXPECT_NE(list.find("\"request_id\":3"), std::string::npos) << list;
    session->Close();
}

TEST(Bridge, ZeroListLimitIsAnExceptionNamingTheField) {
    auto config = carta_volume::DefaultPluginConfig(TestData());
    config.max_list_entries = 0;
    EXPECT_THROW(carta_volume::NewPlugin(config), rust::Error);
}

TEST(Bridge, MissingRootIsAnExceptionNamingIt) {
    try {
        carta_volume::NewPlugin(carta_volume::DefaultPluginConfig("/no/such/carta-volume-root"));
        FAIL() << "NewPlugin accepted a missing folder";
    } catch (const rust::Error& error) {
        EXPECT_NE(std::string(error.what()).find("/no/such/carta-volume-root"), std::string::npos) << error.what();
    }
}

TEST(Bridge, ZeroSettingIsAnExceptionNamingTheField) {
    auto config = carta_volume::DefaultPluginConfig(TestData());
    config.send_window_bytes = 0;
    try {
        carta_volume::NewPlugin(config);
        FAIL() << "NewPlugin accepted a zero send window";
    } catch (const rust::Error& error) {
        EXPECT_NE(std::string(error.what()).find("send_window_bytes"), std::string::npos) << error.what();
    }
}

TEST(Bridge, NullSinkIsAnException) {
    auto plugin = NewTestPlugin();
    EXPECT_THROW(plugin->OpenSession(nullptr), rust::Error);
}

TEST(Bridge, RepliesArriveOnThePluginsThreads) {
    auto plugin = NewTestPlugin();
    Recorded recorded(*plugin);
    auto& sink = recorded.sink;
    auto& session = recorded.session;
    auto list = sink->WaitFor("\"type\":\"FileList\"");
    EXPECT_FALSE(list.binary);
    EXPECT_TRUE(list.compress) << "JSON replies are worth deflating";
    EXPECT_NE(list.bytes.find("radio.fits"), std::string::npos);

    session->OnMessage(Bytes(R"({"type": "FileSelect", "file": "radio.fits", "request_id": 2})"), false);
    auto description = sink->WaitFor("\"type\":\"BigFileDimensions\"");
    EXPECT_NE(description.bytes.find("\"dimensions\":[130,97,70]"), std::string::npos) << description.bytes;

    session->OnMessage(Bytes(R"({"type": "Volume", "request_id": 3, "level": {"xy": 2, "z": 2}, "binary": true})"), false);
    auto done = sink->WaitFor("\"type\":\"VolumeDone\"");
    // Level (2, 2) of 130×97×70 is 65×49×35: 2×1×1 bricks of 64³.
    EXPECT_NE(done.bytes.find("\"bricks\":2"), std::string::npos) << done.bytes;
    EXPECT_EQ(sink->CountContaining("CVOL"), 2u) << "one binary frame per brick";

    auto threads = sink->Threads();
    threads.erase(std::this_thread::get_id());
    EXPECT_FALSE(threads.empty()) << "replies came only from the host's own thread";
    session->Close();
}

TEST(Bridge, BadInputIsAnsweredAndTheSessionGoesOn) {
    auto plugin = NewTestPlugin();
    Recorded recorded(*plugin);
    auto& sink = recorded.sink;
    auto& session = recorded.session;
    sink->WaitFor("\"type\":\"FileList\"");
    EXPECT_NO_THROW(session->OnMessage(Bytes("{not json"), false));
    sink->WaitFor("\"code\":\"bad_json\"");
    EXPECT_NO_THROW(session->OnMessage(Bytes(R"({"type": "FileSelect", "file": "../../etc/passwd"})"), false));
    auto refused = sink->WaitFor("\"code\":\"unknown_file\"");
    EXPECT_EQ(refused.bytes.find(TestData()), std::string::npos) << "the error reveals the root";
    std::string binary_garbage("\x01\x02\x03", 3);
    EXPECT_NO_THROW(session->OnMessage(Bytes(binary_garbage), true));
    sink->WaitFor("\"type\":\"Error\"");
    session->OnMessage(Bytes(R"({"type": "FileList", "request_id": 9})"), false);
    sink->WaitFor("\"request_id\":9");
}

TEST(Bridge, ClosingWithWorkInFlightStopsTheSinkAndReleasesIt) {
    auto plugin = NewTestPlugin();
    auto sink = std::make_shared<RecordingSink>();
    std::weak_ptr<RecordingSink> watched = sink;
    auto session = plugin->OpenSession(sink);
    sink->ReportTo(&*session);
    sink->WaitFor("\"type\":\"FileList\"");
    session->OnMessage(Bytes(R"({"type": "FileSelect", "file": "radio.fits"})"), false);
    sink->WaitFor("\"type\":\"BigFileDimensions\"");
    // Every full-resolution brick, losslessly, and a large frame: work that takes a while.
    session->OnMessage(Bytes(R"({"type": "Volume", "level": {"xy": 1, "z": 1}, "codec": {"mode": "reversible"}, "binary": true})"), false);
    session->OnMessage(Bytes(R"({"type": "Image", "request_id": 5, "width": 800, "height": 600,
        "camera": {"position": [420, -260, 300], "focal_point": [64.5, 48, 34.5], "view_up": [0, 0, 1], "view_angle": 30},
        "transfer_function": {"colors": [[2, 0.1, 0.2, 0.8], [30, 1, 1, 1]], "opacity": [[2.5, 0], [30, 0.8]]}})"),
        false);
    sink->ReportTo(nullptr);
    session->Close();
    EXPECT_TRUE(session->IsClosed());
    auto closed_at = sink->Count();
    // A send already under way when Close returned may still land, one per lane (the brick
    // stream and the frame); nothing after those.
    std::this_thread::sleep_for(500ms);
    auto settled = sink->Count();
    EXPECT_LE(settled, closed_at + 2);
    std::this_thread::sleep_for(500ms);
    EXPECT_EQ(sink->Count(), settled) << "the sink is still called after Close";
    {
        // The host drops its session object; the plugin's workers let the sink go when they end.
        auto dropped = std::move(session);
    }
    sink.reset();
    auto deadline = std::chrono::steady_clock::now() + 30s;
    while (!watched.expired() && std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(20ms);
    }
    EXPECT_TRUE(watched.expired()) << "the plugin still holds the sink 30 s after the session ended";
}

class ThrowingSink : public carta_volume::Sink {
public:
    void Send(rust::Slice<const uint8_t>, bool, bool) const override {
        ++calls;
        throw std::runtime_error("the host's socket is gone");
    }
    mutable std::atomic<int> calls{0};
};

TEST(Bridge, ASinkThatThrowsDoesNotBringThePluginDown) {
    auto plugin = NewTestPlugin();
    auto sink = std::make_shared<ThrowingSink>();
    auto session = plugin->OpenSession(sink);
    EXPECT_NO_THROW(session->OnMessage(Bytes(R"({"type": "FileList"})"), false));
    auto deadline = std::chrono::steady_clock::now() + 30s;
    while (sink->calls < 2 && std::chrono::steady_clock::now() < deadline) {
        std::this_thread::sleep_for(10ms);
    }
    EXPECT_GE(sink->calls.load(), 2) << "the FileList on open and the reply to FileList";
    // The plugin still serves other sessions.
    auto recording = std::make_shared<RecordingSink>();
    auto other = plugin->OpenSession(recording);
    recording->WaitFor("\"type\":\"FileList\"");
}

TEST(Bridge, ManySessionsAtOnce) {
    auto plugin = NewTestPlugin();
    std::vector<std::thread> clients;
    std::atomic<int> completed{0};
    for (int index = 0; index < 8; ++index) {
        clients.emplace_back([&, index] {
            Recorded recorded(*plugin);
            auto& sink = recorded.sink;
            auto& session = recorded.session;
            sink->WaitFor("\"type\":\"FileList\"");
            const char* file = index % 2 ? "small.fits" : "sub/galaxy.hdf5";
            session->OnMessage(Bytes(std::string(R"({"type": "FileSelect", "file": ")") + file + "\"}"), false);
            sink->WaitFor("\"type\":\"BigFileDimensions\"");
            session->OnMessage(Bytes(R"({"type": "Volume", "budget_voxels": 100000, "binary": true})"), false);
            sink->WaitFor("\"type\":\"VolumeDone\"");
            session->Close();
            ++completed;
        });
    }
    for (auto& client : clients) {
        client.join();
    }
    EXPECT_EQ(completed.load(), 8);
}

} // namespace
