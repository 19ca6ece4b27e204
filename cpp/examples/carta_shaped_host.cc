// carta-shaped-host: a test host that behaves like CARTA's backend wherever the plugin can tell,
// with the seam of volume_seam.h added the way docs/integrating-with-carta.md says:
// - binary frames are the host's own: one shorter than CARTA's 8-byte event header is dropped
//   silently, REGISTER_VIEWER is acknowledged; the plugin never sees any of them;
// - text "PING" is answered "PONG" by the host, as CARTA does;
// - the WebSocket upgrade is refused without the auth token (`token` in the URL query or the
//   `carta-auth-token` header), as CARTA's ValidateAuthToken does;
// - the plugin runs with DefaultPluginConfig: nothing is sent until the client asks;
// - SIGINT (and SIGTERM) run a handler that calls exit(0), as CARTA's ExitBackend does, with
//   the one line the plugin asks for before it;
// - with --exit-timeout S, S seconds after the last session closes (and with --initial-timeout
//   S, S seconds after start without a session) SIGALRM runs CARTA's other exit path,
//   ExitNoSessions: exit(0) from the handler when no session is open, with the same line first.
// CTest runs the conformance suite against it (tests/CMakeLists.txt).
//
//   carta-shaped-host DIR [--host 127.0.0.1] [--port 3002] [--token TOKEN] [--threads 0]

#include <unistd.h>

#include <atomic>
#include <climits>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>

#include <App.h>

#include "volume_seam.h"

namespace {

// CARTA's event types (its ICD's EventType enum): REGISTER_VIEWER 1, REGISTER_VIEWER_ACK 18.
constexpr uint16_t kRegisterViewer = 1;
constexpr uint16_t kRegisterViewerAck = 18;
constexpr uint16_t kIcdVersion = 28;

struct EventHeader {
    uint16_t type;
    uint16_t icd_version;
    uint32_t request_id;
};

std::string auth_token;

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

// The host's own binary protocol, as far as a test can tell it apart from the plugin's.
void OnBinaryMessage(example::WSType* ws, std::string_view message) {
    if (message.size() < sizeof(EventHeader)) {
        return; // CARTA drops it without a word
    }
    EventHeader head;
    std::memcpy(&head, message.data(), sizeof(head));
    if (head.type == kRegisterViewer) {
        EventHeader ack{kRegisterViewerAck, kIcdVersion, head.request_id};
        ws->send(std::string_view(reinterpret_cast<const char*>(&ack), sizeof(ack)), uWS::OpCode::BINARY);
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
        } else if (!argument.empty() && argument[0] != '-' && root.empty()) {
            root = argument;
        } else {
            std::fprintf(stderr,
                         "usage: %s DIR [--host H] [--port N] [--token TOKEN] [--threads N] [--exit-timeout S] "
                         "[--initial-timeout S]\n",
                         argv[0]);
            return 2;
        }
    }
    char resolved[PATH_MAX];
    if (root.empty() || !realpath(root.c_str(), resolved)) {
        std::fprintf(stderr, "carta-shaped-host: %s: no such folder\n", root.c_str());
        return 1;
    }

    struct sigaction exit_handler {};
    exit_handler.sa_handler = ExitBackend;
    sigemptyset(&exit_handler.sa_mask);
    sigaction(SIGINT, &exit_handler, nullptr);
    sigaction(SIGTERM, &exit_handler, nullptr);
    struct sigaction no_sessions_handler {};
    no_sessions_handler.sa_handler = ExitNoSessions;
    sigemptyset(&no_sessions_handler.sa_mask);
    sigaction(SIGALRM, &no_sessions_handler, nullptr);

    auto config = carta_volume::DefaultPluginConfig(resolved);
    config.worker_threads = threads;
    // Lives as long as the process, as CARTA's SessionManager does.
    auto* seam = new example::VolumeSeam(uWS::Loop::get(), config);
    uint32_t session_number = 0;

    uWS::App app;
    uWS::App::WebSocketBehavior<example::PerSocketData> behavior;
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
        response->template upgrade<example::PerSocketData>({++session_number, "127.0.0.1"}, key, protocol, extensions, context);
    };
    behavior.open = [seam](example::WSType* ws) {
        ++open_sessions;
        seam->OnConnect(ws);
    };
    behavior.message = [seam](example::WSType* ws, std::string_view message, uWS::OpCode op_code) {
        if (seam->Claim(ws, message, op_code)) {
            return;
        }
        if (op_code == uWS::OpCode::BINARY) {
            OnBinaryMessage(ws, message);
        } else if (message == "PING") {
            ws->send("PONG", uWS::OpCode::TEXT);
        }
    };
    behavior.drain = [seam](example::WSType* ws) { seam->OnDrain(ws); };
    behavior.close = [seam](example::WSType* ws, int /*code*/, std::string_view /*message*/) {
        // Close first, before anything that could return early (CARTA returns early on close
        // code 4003, before its own cleanup).
        seam->OnDisconnect(ws);
        if (--open_sessions == 0 && exit_timeout_s > 0) {
            alarm(exit_timeout_s);
        }
    };
    app.ws<example::PerSocketData>("/*", std::move(behavior));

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
