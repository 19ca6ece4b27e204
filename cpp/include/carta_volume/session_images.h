// SPDX-License-Identifier: GPL-3.0-or-later
// How one connection's host-side session (CARTA's Session) reaches the plugin's session to
// register the images it opens: a small copyable handle the seam hands out
// (VolumeSeam::Images), kept by the host's session and called from any thread — CARTA's
// OnOpenFile runs on the loop for OPEN_FILE and on a worker thread for the images it makes
// (moment maps). It holds the seam weakly: once the seam or the connection has gone, Open says
// so and Close does nothing; no pointer of it outlives either.
//
// Needs no uWebSockets header, so CARTA's Session.h can include it.

#ifndef CARTA_VOLUME_SESSION_IMAGES_H_
#define CARTA_VOLUME_SESSION_IMAGES_H_

#include <cstdint>
#include <memory>
#include <string>
#include <utility>

#include "carta_volume/host_image.h"

namespace carta_volume {

// What a seam implements for SessionImages (carta_volume::VolumeSeam does). Thread-safe.
class ImageRegistry {
public:
    virtual ~ImageRegistry() = default;
    // Empty when `image` is served under `file_id` in the connection `session_id`'s 3-D
    // session, else why not.
    virtual std::string OpenImage(uint32_t session_id, int32_t file_id, std::shared_ptr<HostImage> image) = 0;
    // file_id -1: every image of the connection, as CARTA's CLOSE_FILE.
    virtual void CloseImage(uint32_t session_id, int32_t file_id) = 0;
};

class SessionImages {
public:
    // Empty: Open answers that there is no 3-D view (a host session made before the seam's).
    SessionImages() = default;
    SessionImages(std::weak_ptr<ImageRegistry> registry, uint32_t session_id) : _registry(std::move(registry)), _session_id(session_id) {}

    // Session::OnOpenFile, both overloads, once the frame is open; any thread. Empty when
    // registered, else why not (CARTA: log it; the 2-D image is open either way).
    std::string Open(int32_t file_id, std::shared_ptr<HostImage> image) const {
        auto registry = _registry.lock();
        if (!registry) {
            return "the 3-D view of this connection has ended";
        }
        return registry->OpenImage(_session_id, file_id, std::move(image));
    }

    // Session::OnCloseFile (and wherever CARTA deletes a frame); any thread.
    void Close(int32_t file_id) const {
        if (auto registry = _registry.lock()) {
            registry->CloseImage(_session_id, file_id);
        }
    }

private:
    std::weak_ptr<ImageRegistry> _registry;
    uint32_t _session_id = 0;
};

} // namespace carta_volume

#endif // CARTA_VOLUME_SESSION_IMAGES_H_
