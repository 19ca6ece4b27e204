// SPDX-License-Identifier: GPL-3.0-or-later
// carta-shaped-host: a test host that behaves like CARTA's backend wherever the plugin can tell,
// with the seam of carta_volume/volume_seam.h added the way docs/integrating-with-carta.md says:
// - binary frames are the host's own: one shorter than CARTA's 8-byte event header is dropped
//   silently, REGISTER_VIEWER is acknowledged; the plugin never sees any of them;
// - OPEN_FILE opens the image through casacore (a CASA image, MIRIAD, FITS) or, for an IDIA
//   HDF5 file, through libhdf5, as CARTA's loaders do, answers OPEN_FILE_ACK, then sends the
//   image's REGION_HISTOGRAM_DATA unasked, as CARTA does; the image is registered with the
//   plugin under the client's file_id through the host session's SessionImages, the shipped
//   carta_volume::CasacoreImage over casacore's image. CLOSE_FILE releases it (-1: all);
// - an image expression (lel_expr) is what CARTA's generated images are, an image only in the
//   host's memory: it is opened and registered on a worker thread, as CARTA's moment maps are,
//   and its OPEN_FILE_ACK deferred to the loop;
// - text "PING" is answered "PONG" by the host, as CARTA does; the seam's Claim sits in the text
//   branch, where CARTA's text frames go;
// - the WebSocket upgrade is refused without the auth token (`token` in the URL query or the
//   `carta-auth-token` header), as CARTA's ValidateAuthToken does;
// - with --idle-timeout S, a connection is closed when a PING arrives S seconds or more after its
//   client's last message, as CARTA's --idle_timeout does (CARTA checks on PING only: a silent
//   client stays); binary messages and the plugin's count as messages;
// - the plugin runs with DefaultPluginConfig: nothing is sent until the client asks;
// - SIGINT (and SIGTERM) run a handler that calls exit(0), as CARTA's ExitBackend does, with
//   the one line the plugin asks for before it;
// - with --exit-timeout S, S seconds after the last session closes (and with --initial-timeout
//   S, S seconds after start without a session) SIGALRM runs CARTA's other exit path,
//   ExitNoSessions: exit(0) from the handler when no session is open, with the same line first.
// CTest runs the conformance suite against it (tests/CMakeLists.txt).
//
//   carta-shaped-host DIR [--host 127.0.0.1] [--port 3002] [--token TOKEN] [--threads 0]
//                         [--exit-timeout S] [--initial-timeout S] [--idle-timeout S]

#include <App.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <climits>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <thread>
#include <unordered_map>

#include "carta_volume/casacore_image.h"
#include "carta_volume/session_images.h"
#include "carta_volume/volume_seam.h"
#include "carta_wire.h"
#include "casacore_image.h"
#include "hdf5_image.h"

namespace {

// CARTA's per-socket data and socket type (SessionManager.h).
struct PerSocketData {
    uint32_t session_id;
    std::string address;
};
using WSType = uWS::WebSocket<false, true, PerSocketData>;
using Seam = carta_volume::VolumeSeam<WSType>;

// CARTA's Session, as far as the seam reaches it: the two lines the guide adds (a
// SessionImages member and its setter) and the idle timestamp.
struct Session {
    explicit Session(WSType* ws) : socket(ws) {}

    WSType* socket;
    std::chrono::steady_clock::time_point last_message = std::chrono::steady_clock::now();
    carta_volume::SessionImages volume_images;

    void SetVolumeImages(carta_volume::SessionImages images) {
        volume_images = std::move(images);
    }
    void UpdateLastMessageTimestamp() {
        last_message = std::chrono::steady_clock::now();
    }
};

// The loop thread's: CARTA's SessionManager::_sessions.
std::unordered_map<uint32_t, std::unique_ptr<Session>> sessions;
uWS::Loop* loop = nullptr;

std::string auth_token;
std::string top_level_folder;
std::chrono::seconds idle_timeout{0};

// Whether a resolved path is the top-level folder or inside it (CARTA's default top level is
// "/": then every path is).
bool InTopLevel(const std::string& real) {
    std::string prefix = top_level_folder == "/" ? "/" : top_level_folder + "/";
    return real == top_level_folder || real.compare(0, prefix.size(), prefix) == 0;
}

// CARTA's ExitBackend, plus the plugin's line: no plugin work may be under way while exit()
// runs the libraries' exit handlers (Mesa's, LLVM's, libhdf5's).
// CARTA exits 0 either way; this host says when the plugin's work outlived the wait, so that
// the conformance suite's stop check fails then.
void ExitBackend(int /*signal*/) {
    bool quiet = carta_volume::PrepareForExit(10000);
    exit(quiet ? 0 : 3);
}

// CARTA's ExitNoSessions (SIGALRM, armed by --exit_timeout and --initial_timeout): exits when
// no session is open, the plugin stopped first as for ExitBackend. The plugin's threads block
// SIGALRM, so this never runs on one of them (it would wait for itself).
std::atomic<int> open_sessions{0};
unsigned int exit_timeout_s = 0;

void ExitNoSessions(int /*signal*/) {
    if (open_sessions.load() == 0) {
        bool quiet = carta_volume::PrepareForExit(10000);
        exit(quiet ? 0 : 3);
    }
}

bool ValidateAuthToken(uWS::HttpRequest* request) {
    if (auth_token.empty()) {
        return true;
    }
    return request->getHeader("carta-auth-token") == auth_token || request->getQuery("token") == auth_token;
}

// `relative` resolved under the top-level folder into `real`; empty when it exists inside it,
// else why not.
std::string InsideTopLevel(const std::string& relative, std::string& real) {
    char resolved[PATH_MAX];
    std::string path = top_level_folder + "/" + relative;
    if (!realpath(path.c_str(), resolved)) {
        return relative + ": no such file";
    }
    real = resolved;
    return InTopLevel(real) ? std::string() : relative + ": outside the top-level folder";
}

// The rule for every image an expression reads: it exists, and inside the top-level folder once
// links are followed.
bool ReadableInTopLevel(const std::string& path) {
    char resolved[PATH_MAX];
    return realpath(path.c_str(), resolved) && InTopLevel(resolved);
}

// Whether the file at `path` begins with `signature`.
bool BeginsWith(const std::string& path, std::string_view signature) {
    std::string head(signature.size(), '\0');
    FILE* file = std::fopen(path.c_str(), "rb");
    if (!file) {
        return false;
    }
    size_t read = std::fread(head.data(), 1, head.size(), file);
    std::fclose(file);
    return read == head.size() && head == signature;
}

bool IsHdf5(const std::string& path) {
    return BeginsWith(path, std::string_view("\x89HDF\r\n\x1a\n", 8));
}

bool IsFits(const std::string& path) {
    return BeginsWith(path, "SIMPLE");
}

// What CARTA's OPEN_FILE_ACK says of `image`: its name, kind, shape and header.
carta_wire::FileDescription Describe(const carta_volume::HostImage& image, int32_t type) {
    carta_wire::FileDescription file;
    file.name = std::string(image.Name());
    file.type = type;
    carta_volume::ImageShape shape = image.Shape();
    file.width = static_cast<int32_t>(shape.x);
    file.height = static_cast<int32_t>(shape.y);
    file.depth = static_cast<int32_t>(shape.z);
    for (const auto& entry : image.Header()) {
        file.header.emplace_back(std::string(entry.key), std::string(entry.value));
    }
    return file;
}

void SendAck(
    WSType* ws, uint32_t request_id, int32_t file_id, const std::string& error, const carta_wire::FileDescription* file = nullptr) {
    ws->send(carta_wire::Frame(carta_wire::kOpenFileAck, request_id, carta_wire::OpenFileAck(error.empty(), file_id, error, file)),
        uWS::OpCode::BINARY);
    if (error.empty()) {
        ws->send(carta_wire::Frame(carta_wire::kRegionHistogramData, 0, carta_wire::RegionHistogramData(file_id)), uWS::OpCode::BINARY);
    }
}

// CARTA's second OnOpenFile overload, for the images it makes, run on a worker thread as its
// moment generator runs: the image is registered from there and the ack deferred to the loop,
// where the socket may have closed meanwhile.
void OpenExpressionOnWorker(
    uint32_t session_id, carta_volume::SessionImages images, carta_wire::OpenFile request, uint32_t request_id, std::string directory) {
    std::thread([session_id, images, request, request_id, directory]() {
        // casacore's expression parser keeps the names it read in static state.
        static std::mutex parsing;
        std::string error;
        carta_wire::FileDescription file;
        try {
            std::lock_guard<std::mutex> lock(parsing);
            auto image = example::OpenExpression(request.file, directory, ReadableInTopLevel);
            error = images.Open(request.file_id, image);
            file = Describe(*image, 0);
        } catch (const std::exception& failure) {
            error = failure.what();
        }
        if (!error.empty()) {
            error = request.file + ": " + error;
        }
        loop->defer([session_id, request_id, file_id = request.file_id, error, file]() {
            auto session = sessions.find(session_id);
            if (session != sessions.end()) {
                SendAck(session->second->socket, request_id, file_id, error, &file);
            }
        });
    }).detach();
}

// OPEN_FILE: the image at DIRECTORY/FILE under the top-level folder (HDU `hdu` of a FITS file),
// opened with casacore (an IDIA HDF5 file with libhdf5) and registered under the client's
// file_id; why not, in OPEN_FILE_ACK's message, as CARTA does. An expression goes to a worker.
void OnOpenFile(Session& session, uint32_t session_id, const carta_wire::OpenFile& request, uint32_t request_id) {
    std::string relative = request.directory.empty() ? request.file : request.directory + "/" + request.file;
    std::string real;
    std::string error = request.file.empty()
                            ? relative + ": no such file"
                            : InsideTopLevel(request.lel_expr ? (request.directory.empty() ? "." : request.directory) : relative, real);
    if (error.empty() && request.lel_expr) {
        OpenExpressionOnWorker(session_id, session.volume_images, request, request_id, real);
        return;
    }
    carta_wire::FileDescription file;
    if (error.empty()) {
        try {
            std::shared_ptr<carta_volume::HostImage> image;
            bool hdf5 = IsHdf5(real);
            if (hdf5) {
                image = std::make_shared<example::Hdf5Image>(real, relative);
            } else {
                image = example::OpenFile(real, relative, request.hdu);
            }
            error = session.volume_images.Open(request.file_id, image);
            file = Describe(*image, hdf5 ? 4 : (IsFits(real) ? 3 : 0));
        } catch (const std::exception& failure) {
            error = failure.what();
        }
        if (!error.empty()) {
            error = relative + ": " + error;
        }
    }
    SendAck(session.socket, request_id, request.file_id, error, &file);
}

// The host's own binary protocol, as far as a test can tell it apart from the plugin's.
void OnBinaryMessage(Session& session, uint32_t session_id, std::string_view message) {
    carta_wire::EventHeader head;
    if (!carta_wire::ReadHeader(message, head)) {
        return; // CARTA drops it without a word
    }
    session.UpdateLastMessageTimestamp();
    std::string_view body = message.substr(sizeof(head));
    switch (head.type) {
        case carta_wire::kRegisterViewer:
            session.socket->send(carta_wire::Frame(carta_wire::kRegisterViewerAck, head.request_id, {}), uWS::OpCode::BINARY);
            break;
        case carta_wire::kOpenFile: {
            carta_wire::OpenFile request;
            if (carta_wire::Decode(body, request)) {
                OnOpenFile(session, session_id, request, head.request_id);
            } else {
                SendAck(session.socket, head.request_id, request.file_id, "OPEN_FILE: a malformed message");
            }
            break;
        }
        case carta_wire::kCloseFile: {
            int32_t file_id;
            if (carta_wire::DecodeCloseFile(body, file_id)) {
                session.volume_images.Close(file_id);
            }
            break;
        }
        default:
            break;
    }
}

} // namespace

int main(int argc, char** argv) {
    std::string root, host = "127.0.0.1";
    int port = 3002;
    size_t threads = 0;
    unsigned int initial_timeout_s = 0;
    for (int i = 1; i < argc; ++i) {
        std::string argument = argv[i];
        bool has_value = i + 1 < argc;
        if (argument == "--host" && has_value) {
            host = argv[++i];
        } else if (argument == "--port" && has_value) {
            port = std::atoi(argv[++i]);
        } else if (argument == "--token" && has_value) {
            auth_token = argv[++i];
        } else if (argument == "--threads" && has_value) {
            threads = std::strtoul(argv[++i], nullptr, 10);
        } else if (argument == "--exit-timeout" && has_value) {
            exit_timeout_s = static_cast<unsigned int>(std::strtoul(argv[++i], nullptr, 10));
        } else if (argument == "--initial-timeout" && has_value) {
            initial_timeout_s = static_cast<unsigned int>(std::strtoul(argv[++i], nullptr, 10));
        } else if (argument == "--idle-timeout" && has_value) {
            idle_timeout = std::chrono::seconds(std::strtoul(argv[++i], nullptr, 10));
        } else if (!argument.empty() && argument[0] != '-' && root.empty()) {
            root = argument;
        } else {
            std::fprintf(stderr,
                "usage: %s DIR [--host H] [--port N] [--token TOKEN] [--threads N] [--exit-timeout S] "
                "[--initial-timeout S] [--idle-timeout S]\n",
                argv[0]);
            return 2;
        }
    }
    char resolved[PATH_MAX];
    if (root.empty() || !realpath(root.c_str(), resolved)) {
        std::fprintf(stderr, "carta-shaped-host: %s: no such folder\n", root.c_str());
        return 1;
    }
    top_level_folder = resolved;

    struct sigaction exit_handler {};
    exit_handler.sa_handler = ExitBackend;
    sigemptyset(&exit_handler.sa_mask);
    sigaction(SIGINT, &exit_handler, nullptr);
    sigaction(SIGTERM, &exit_handler, nullptr);
    struct sigaction no_sessions_handler {};
    no_sessions_handler.sa_handler = ExitNoSessions;
    sigemptyset(&no_sessions_handler.sa_mask);
    sigaction(SIGALRM, &no_sessions_handler, nullptr);

    loop = uWS::Loop::get();
    auto config = carta_volume::DefaultPluginConfig(resolved);
    config.worker_threads = threads;
    // Lives as long as the process, as CARTA's SessionManager does (CARTA exits from its signal
    // handlers without destroying it).
    auto* seam =
        new Seam(loop, config, [](const std::string& message) { std::fprintf(stderr, "carta-shaped-host: %s\n", message.c_str()); });
    uint32_t session_number = 0;

    uWS::App app;
    uWS::App::WebSocketBehavior<PerSocketData> behavior;
    behavior.compression = uWS::DEDICATED_COMPRESSOR_256KB;
    behavior.maxPayloadLength = 256 * 1024 * 1024;
    behavior.maxBackpressure = 0;
    behavior.upgrade = [&](uWS::HttpResponse<false>* response, uWS::HttpRequest* request, us_socket_context_t* context) {
        if (!ValidateAuthToken(request)) {
            std::fprintf(stderr, "carta-shaped-host: incorrect or missing auth token; closing the connection\n");
            response->close();
            return;
        }
        auto key = request->getHeader("sec-websocket-key");
        auto protocol = request->getHeader("sec-websocket-protocol");
        auto extensions = request->getHeader("sec-websocket-extensions");
        response->template upgrade<PerSocketData>({++session_number, "127.0.0.1"}, key, protocol, extensions, context);
    };
    behavior.open = [seam](WSType* ws) {
        ++open_sessions;
        uint32_t session_id = ws->getUserData()->session_id;
        auto& session = sessions[session_id] = std::make_unique<Session>(ws);
        seam->OnConnect(ws);
        session->SetVolumeImages(seam->Images(session_id));
    };
    // CARTA's SessionManager::OnMessage: binary frames in its switch, text frames in the other
    // branch, where the seam's Claim goes.
    behavior.message = [seam](WSType* ws, std::string_view message, uWS::OpCode op_code) {
        uint32_t session_id = ws->getUserData()->session_id;
        auto found = sessions.find(session_id);
        if (found == sessions.end()) {
            return;
        }
        Session& session = *found->second;
        if (op_code == uWS::OpCode::BINARY) {
            OnBinaryMessage(session, session_id, message);
        } else if (op_code == uWS::OpCode::TEXT) {
            if (seam->Claim(ws, message, op_code)) {
                session.UpdateLastMessageTimestamp();
                return;
            }
            if (message == "PING") {
                auto idle = std::chrono::steady_clock::now() - session.last_message;
                if (idle_timeout.count() > 0 && idle >= idle_timeout) {
                    std::fprintf(stderr, "carta-shaped-host: client %u has been idle for %lld seconds. Disconnecting\n", session_id,
                        static_cast<long long>(std::chrono::duration_cast<std::chrono::seconds>(idle).count()));
                    ws->close();
                } else {
                    ws->send("PONG", uWS::OpCode::TEXT);
                }
            }
        }
    };
    behavior.drain = [seam](WSType* ws) { seam->OnDrain(ws); };
    behavior.close = [seam](WSType* ws, int /*code*/, std::string_view /*message*/) {
        // Close first, before anything that could return early (CARTA returns early on close
        // code 4003, before its own cleanup).
        seam->OnDisconnect(ws);
        sessions.erase(ws->getUserData()->session_id);
        if (--open_sessions == 0 && exit_timeout_s > 0) {
            alarm(exit_timeout_s);
        }
    };
    app.ws<PerSocketData>("/*", std::move(behavior));

    bool listening = false;
    app.listen(host, port, [&](us_listen_socket_t* socket) {
        if (socket) {
            listening = true;
            port = us_socket_local_port(0, reinterpret_cast<us_socket_t*>(socket));
        }
    });
    if (!listening) {
        std::fprintf(stderr, "carta-shaped-host: cannot listen on %s:%d\n", host.c_str(), port);
        return 1;
    }
    std::printf("serving %s on ws://%s:%d\n", resolved, host.c_str(), port);
    std::fflush(stdout);
    if (initial_timeout_s > 0) {
        alarm(initial_timeout_s);
    }
    app.run();
    return 0;
}
