// SPDX-License-Identifier: GPL-3.0-or-later
// What the C++ tests share: the test data folder, a sink that records what the plugin sends,
// and a session bound to such a sink.

#ifndef CARTA_VOLUME_TESTS_RECORDING_SINK_H_
#define CARTA_VOLUME_TESTS_RECORDING_SINK_H_

#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <memory>
#include <mutex>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "carta_volume/plugin.h"

namespace carta_volume_test {

using namespace std::chrono_literals;

inline std::string TestData() {
    const char* dir = std::getenv("CARTA_VOLUME_TEST_DATA");
    return dir ? dir : "";
}

struct Message {
    std::string bytes;
    bool binary;
    bool compress;
};

// Records what the plugin sends and on which threads; reports each message written at once, as
// a host with an empty socket buffer would, when it is given the session to report to.
class RecordingSink : public carta_volume::Sink {
public:
    void Send(rust::Slice<const uint8_t> bytes, bool binary, bool compress) const override {
        {
            std::lock_guard<std::mutex> guard(_mutex);
            _messages.push_back({std::string(reinterpret_cast<const char*>(bytes.data()), bytes.size()), binary, compress});
            _threads.insert(std::this_thread::get_id());
            _changed.notify_all();
        }
        // Reporting may make the plugin send the next message from this very call, hence the
        // recursive lock; ReportTo waits for a report under way, so the session outlives it.
        std::lock_guard<std::recursive_mutex> guard(_report_mutex);
        if (_session) {
            _session->OnSent(bytes.size(), 0);
        }
    }

    void ReportTo(const carta_volume::Session* session) {
        std::lock_guard<std::recursive_mutex> guard(_report_mutex);
        _session = session;
    }

    // Waits until a message containing `text` arrives; returns it.
    Message WaitFor(const std::string& text, std::chrono::seconds timeout = 60s) {
        std::unique_lock<std::mutex> lock(_mutex);
        Message found;
        bool arrived = _changed.wait_for(lock, timeout, [&] {
            for (; _read < _messages.size(); ++_read) {
                if (_messages[_read].bytes.find(text) != std::string::npos) {
                    found = _messages[_read++];
                    return true;
                }
            }
            return false;
        });
        if (!arrived) {
            throw std::runtime_error("no message containing " + text);
        }
        return found;
    }

    size_t Count() const {
        std::lock_guard<std::mutex> guard(_mutex);
        return _messages.size();
    }

    size_t CountContaining(const std::string& text) const {
        std::lock_guard<std::mutex> guard(_mutex);
        size_t count = 0;
        for (const auto& message : _messages) {
            count += message.bytes.find(text) != std::string::npos;
        }
        return count;
    }

    std::set<std::thread::id> Threads() const {
        std::lock_guard<std::mutex> guard(_mutex);
        return _threads;
    }

private:
    mutable std::mutex _mutex;
    mutable std::condition_variable _changed;
    mutable std::vector<Message> _messages;
    mutable std::set<std::thread::id> _threads;
    mutable std::recursive_mutex _report_mutex;
    const carta_volume::Session* _session = nullptr;
    size_t _read = 0;
};

// A session with its recording sink, which stops reporting to it before it is destroyed.
struct Recorded {
    explicit Recorded(const carta_volume::Plugin& plugin) : sink(std::make_shared<RecordingSink>()), session(plugin.OpenSession(sink)) {
        sink->ReportTo(&*session);
    }
    ~Recorded() {
        sink->ReportTo(nullptr);
    }
    std::shared_ptr<RecordingSink> sink;
    rust::Box<carta_volume::Session> session;
};

inline rust::Slice<const uint8_t> Bytes(const std::string& text) {
    return rust::Slice<const uint8_t>(reinterpret_cast<const uint8_t*>(text.data()), text.size());
}

} // namespace carta_volume_test

#endif // CARTA_VOLUME_TESTS_RECORDING_SINK_H_
