// SPDX-License-Identifier: GPL-3.0-or-later
// The seam CARTA adds (carta_volume/volume_seam.h), with a loop whose deferred work the test
// runs itself and sockets that record what is written to them: replies reach the socket on the
// loop; nothing is written to a socket that closed, after the loop ended, or after the seam was
// destroyed with work deferred; images registered from worker threads while the socket closes
// are never read after the close; a file id released twice, and -1, are handled.

#include "carta_volume/volume_seam.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "carta_volume/session_images.h"
#include "recording_sink.h"

namespace {

using namespace std::chrono_literals;
using carta_volume_test::TestData;

struct SocketData {
    uint32_t session_id;
};

// What the seam calls of a uWS::WebSocket.
struct FakeSocket {
    SocketData data;
    std::vector<std::string> written;

    SocketData* getUserData() {
        return &data;
    }
    bool send(std::string_view message, uWS::OpCode /*op_code*/, bool /*compress*/) {
        written.emplace_back(message);
        return true;
    }
    size_t getBufferedAmount() const {
        return 0;
    }
};

// What the seam calls of a uWS::Loop: deferred work is kept until the test runs it (on the
// test's thread, the "loop thread").
class FakeLoop {
public:
    void defer(std::function<void()> work) {
        std::lock_guard<std::mutex> lock(_mutex);
        _work.push_back(std::move(work));
    }

    size_t Pending() {
        std::lock_guard<std::mutex> lock(_mutex);
        return _work.size();
    }

    // Waits until at least `count` pieces of work are deferred.
    bool WaitFor(size_t count, std::chrono::seconds timeout = 60s) {
        auto end = std::chrono::steady_clock::now() + timeout;
        while (Pending() < count) {
            if (std::chrono::steady_clock::now() > end) {
                return false;
            }
            std::this_thread::sleep_for(1ms);
        }
        return true;
    }

    void RunDeferred() {
        std::vector<std::function<void()>> work;
        {
            std::lock_guard<std::mutex> lock(_mutex);
            work.swap(_work);
        }
        for (auto& piece : work) {
            piece();
        }
    }

private:
    std::mutex _mutex;
    std::vector<std::function<void()>> _work;
};

using Seam = carta_volume::VolumeSeam<FakeSocket, FakeLoop>;

// An image a worker thread registers; counts reads, and reads after it was told the socket
// closed.
class CountedImage : public carta_volume::HostImage {
public:
    explicit CountedImage(const std::atomic<bool>& closed) : _closed(closed) {}

    rust::String Name() const override {
        return "moment.image";
    }
    carta_volume::ImageShape Shape() const override {
        return {16, 12, 8};
    }
    rust::Vec<carta_volume::HeaderEntry> Header() const override {
        return {};
    }
    void Read(const carta_volume::ImageRegion& /*region*/, rust::Slice<float> out) const override {
        if (_closed) {
            reads_after_close++;
        }
        for (auto& value : out) {
            value = 1.0f;
        }
    }

    mutable std::atomic<int> reads_after_close{0};

private:
    const std::atomic<bool>& _closed;
};

std::string FileList() {
    return R"({"type": "FileList", "request_id": 1})";
}

TEST(VolumeSeam, RepliesAreWrittenOnTheLoop) {
    FakeLoop loop;
    Seam seam(&loop, carta_volume::DefaultPluginConfig(TestData()));
    FakeSocket socket{{7}, {}};
    seam.OnConnect(&socket);
    EXPECT_FALSE(seam.Claim(&socket, "PING", uWS::OpCode::TEXT));
    EXPECT_FALSE(seam.Claim(&socket, "\x01\x00\x1c\x00\x00\x00\x00\x00", uWS::OpCode::BINARY));
    EXPECT_TRUE(seam.Claim(&socket, FileList(), uWS::OpCode::TEXT));
    ASSERT_TRUE(loop.WaitFor(1));
    EXPECT_TRUE(socket.written.empty()) << "written before the loop ran";
    loop.RunDeferred();
    ASSERT_EQ(socket.written.size(), 1u);
    EXPECT_NE(socket.written[0].find("\"FileList\""), std::string::npos) << socket.written[0];
    seam.OnDisconnect(&socket);
}

TEST(VolumeSeam, NothingIsWrittenAfterTheSocketClosed) {
    FakeLoop loop;
    Seam seam(&loop, carta_volume::DefaultPluginConfig(TestData()));
    FakeSocket socket{{8}, {}};
    seam.OnConnect(&socket);
    seam.Claim(&socket, FileList(), uWS::OpCode::TEXT);
    ASSERT_TRUE(loop.WaitFor(1));
    seam.OnDisconnect(&socket);
    loop.RunDeferred();
    EXPECT_TRUE(socket.written.empty());
    // A frame for the closed socket is claimed by no one.
    EXPECT_FALSE(seam.Claim(&socket, FileList(), uWS::OpCode::TEXT));
}

TEST(VolumeSeam, DestroyedWithWorkDeferredItWritesNothing) {
    FakeLoop loop;
    FakeSocket socket{{9}, {}};
    carta_volume::SessionImages images;
    {
        Seam seam(&loop, carta_volume::DefaultPluginConfig(TestData()));
        seam.OnConnect(&socket);
        images = seam.Images(9);
        seam.Claim(&socket, FileList(), uWS::OpCode::TEXT);
        ASSERT_TRUE(loop.WaitFor(1));
    }
    loop.RunDeferred();
    EXPECT_TRUE(socket.written.empty());
    // The handle a host session kept outlives the seam harmlessly.
    std::atomic<bool> closed{true};
    EXPECT_NE(images.Open(1, std::make_shared<CountedImage>(closed)), "");
    images.Close(1);
}

TEST(VolumeSeam, NothingIsDeferredAfterTheLoopEnded) {
    FakeLoop loop;
    Seam seam(&loop, carta_volume::DefaultPluginConfig(TestData()));
    FakeSocket socket{{10}, {}};
    seam.OnConnect(&socket);
    seam.OnLoopEnd();
    seam.Claim(&socket, FileList(), uWS::OpCode::TEXT);
    std::this_thread::sleep_for(300ms);
    EXPECT_EQ(loop.Pending(), 0u);
    seam.OnDisconnect(&socket);
}

TEST(VolumeSeam, ImagesRegisteredFromWorkersWhileTheSocketClosesAreNotReadAfterIt) {
    for (int round = 0; round < 20; ++round) {
        FakeLoop loop;
        Seam seam(&loop, carta_volume::DefaultPluginConfig(TestData()));
        FakeSocket socket{{11}, {}};
        seam.OnConnect(&socket);
        carta_volume::SessionImages images = seam.Images(11);
        std::atomic<bool> closed{false};
        std::vector<std::shared_ptr<CountedImage>> made;
        for (int i = 0; i < 8; ++i) {
            made.push_back(std::make_shared<CountedImage>(closed));
        }
        std::vector<std::thread> workers;
        std::atomic<int> registered{0};
        for (int i = 0; i < 8; ++i) {
            workers.emplace_back([&, i] {
                if (images.Open(i, made[i]).empty()) {
                    ++registered;
                    // The frontend selects it at once; the plugin reads it on its threads.
                    seam.Claim(&socket, R"({"type": "FileSelect", "file_id": )" + std::to_string(i) + "}", uWS::OpCode::TEXT);
                }
            });
        }
        std::this_thread::sleep_for(std::chrono::microseconds(100 * round));
        seam.OnDisconnect(&socket);
        // A read that had started when the close returned may finish; none starts after.
        std::this_thread::sleep_for(50ms);
        closed = true;
        for (auto& worker : workers) {
            worker.join();
        }
        std::this_thread::sleep_for(100ms);
        loop.RunDeferred();
        EXPECT_TRUE(socket.written.empty());
        for (auto& image : made) {
            EXPECT_EQ(image->reads_after_close.load(), 0) << "round " << round;
        }
        // Every registration after the close is refused, saying why.
        EXPECT_NE(images.Open(20, made[0]), "");
    }
}

TEST(VolumeSeam, AFileIdReleasedTwiceAndMinusOneAreHandled) {
    FakeLoop loop;
    Seam seam(&loop, carta_volume::DefaultPluginConfig(TestData()));
    FakeSocket socket{{12}, {}};
    seam.OnConnect(&socket);
    carta_volume::SessionImages images = seam.Images(12);
    std::atomic<bool> closed{false};
    ASSERT_EQ(images.Open(3, std::make_shared<CountedImage>(closed)), "");
    ASSERT_EQ(images.Open(4, std::make_shared<CountedImage>(closed)), "");
    images.Close(3);
    images.Close(3);
    auto selected = [&](int file_id) {
        seam.Claim(&socket, R"({"type": "FileSelect", "request_id": 5, "file_id": )" + std::to_string(file_id) + "}", uWS::OpCode::TEXT);
        EXPECT_TRUE(loop.WaitFor(1));
        std::this_thread::sleep_for(50ms);
        loop.RunDeferred();
        std::string reply = socket.written.empty() ? "" : socket.written.back();
        socket.written.clear();
        return reply;
    };
    EXPECT_NE(selected(3).find("unknown_file"), std::string::npos);
    EXPECT_NE(selected(4).find("BigFileDimensions"), std::string::npos);
    images.Close(-1);
    EXPECT_NE(selected(4).find("unknown_file"), std::string::npos);
    // A session id with no connection: refused, said why.
    EXPECT_EQ(seam.Images(99).Open(1, std::make_shared<CountedImage>(closed)), "no 3-D session for this connection");
    seam.OnDisconnect(&socket);
}

} // namespace
