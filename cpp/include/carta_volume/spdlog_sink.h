// SPDX-License-Identifier: GPL-3.0-or-later
// The plugin's log into spdlog, as CARTA logs: install it once, before NewPlugin (or the
// seam), with
//
//     carta_volume::SetLogSink(std::make_shared<carta_volume::SpdlogSink>(), "info");
//
// Each event goes to spdlog's default logger at its level, as "[carta-volume TARGET] MESSAGE".
// Header-only: include it only where the host has spdlog (CARTA does); the plugin never links it.

#ifndef CARTA_VOLUME_SPDLOG_SINK_H_
#define CARTA_VOLUME_SPDLOG_SINK_H_

#include <spdlog/spdlog.h>

#include <cstdint>
#include <string_view>

#include "carta_volume/sink.h"

namespace carta_volume {

class SpdlogSink : public LogSink {
public:
    // Level: 0 error, 1 warn, 2 info, 3 debug, 4 trace (sink.h).
    void Log(uint8_t level, rust::Str target, rust::Str message) const override {
        static constexpr spdlog::level::level_enum kLevels[] = {
            spdlog::level::err, spdlog::level::warn, spdlog::level::info, spdlog::level::debug, spdlog::level::trace};
        spdlog::log(kLevels[level < 5 ? level : 4], "[carta-volume {}] {}", std::string_view(target.data(), target.size()),
            std::string_view(message.data(), message.size()));
    }
};

} // namespace carta_volume

#endif // CARTA_VOLUME_SPDLOG_SINK_H_
