// SPDX-License-Identifier: GPL-3.0-or-later
// Serves DIR through the installed plugin long enough to get the root's FileList.

#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <memory>
#include <mutex>
#include <string>

#include "carta_volume/plugin.h"

namespace {

class FirstMessage : public carta_volume::Sink {
public:
    void Send(rust::Slice<const uint8_t> bytes, bool, bool) const override {
        std::lock_guard<std::mutex> guard(_mutex);
        if (_message.empty()) {
            _message.assign(reinterpret_cast<const char*>(bytes.data()), bytes.size());
        }
        _arrived.notify_all();
    }

    std::string Wait() {
        std::unique_lock<std::mutex> lock(_mutex);
        _arrived.wait_for(lock, std::chrono::seconds(30), [&] { return !_message.empty(); });
        return _message;
    }

private:
    mutable std::mutex _mutex;
    mutable std::condition_variable _arrived;
    mutable std::string _message;
};

} // namespace

int main(int argc, char** argv) {
    if (argc != 2) {
        std::fprintf(stderr, "usage: %s DIR\n", argv[0]);
        return 2;
    }
    auto plugin = carta_volume::NewPlugin(carta_volume::DefaultPluginConfig(argv[1]));
    auto sink = std::make_shared<FirstMessage>();
    auto session = plugin->OpenSession(sink);
    // As inside CARTA: nothing is sent unasked, the client asks for the listing.
    std::string request = R"({"type": "FileList"})";
    session->OnMessage(rust::Slice<const uint8_t>(reinterpret_cast<const uint8_t*>(request.data()), request.size()), false);
    std::string message = sink->Wait();
    std::printf("carta-volume %s: %.80s\n", std::string(carta_volume::Version()).c_str(), message.c_str());
    session->Close();
    return message.find("\"type\":\"FileList\"") == std::string::npos;
}
