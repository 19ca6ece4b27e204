// SPDX-License-Identifier: GPL-3.0-or-later
// What a C++ host includes to use the carta-volume plugin: carta_volume::Plugin (one per
// process), carta_volume::Session (one per connection), and what the host implements:
// carta_volume::Sink (where replies go) and carta_volume::HostImage (an image it opened). See
// docs/integrating-with-carta.md.

#ifndef CARTA_VOLUME_PLUGIN_H_
#define CARTA_VOLUME_PLUGIN_H_

#include "carta-volume-bridge/src/lib.rs.h"
#include "carta_volume/host_image.h"
#include "carta_volume/sink.h"

#endif // CARTA_VOLUME_PLUGIN_H_
