// FrameEncoder: turns module -> host messages into the units a link sends.
//
// A unit is what one write carries: a UDP datagram (one wire message), a
// chunk of the serial byte stream (framed wire messages), one HID report
// (a fragment), or one JSON line. Wire encoders use the pt_wire codec
// (sdk/wire/PROTOCOL.md); the JSON-lines encoder is for debugging and tests.
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "patterntrack/dot_frame.h"
#include "patterntrack/wire/messages.h"

namespace pt::fw {

using Unit = std::vector<uint8_t>;

class FrameEncoder {
 public:
  virtual ~FrameEncoder() = default;
  // Appends the units for one dot frame; false (and *error) if it cannot be encoded.
  virtual bool encode_frame(const DotFrame& frame, std::vector<Unit>* units,
                            std::string* error) = 0;
  // Appends the units for another module -> host message (DeviceInfo, Status,
  // Ack, TimeSyncResponse). Encoders without a use for it append nothing.
  virtual bool encode_message(uint64_t module_id, const wire::Payload& payload,
                              std::vector<Unit>* units, std::string* error) = 0;
};

enum class WireFraming { kDatagram, kStream, kHid };

// JSON lines: {"type":"dot_frame", ..., "dots":[{"u","v","point","intensity","area","quality"}]}
// per frame ("point" is null when the dot was not lifted), and
// {"type":"status", ...} for Status.
std::unique_ptr<FrameEncoder> make_jsonl_encoder();
// Wire protocol via pt_wire (version 2 for a labelled dot frame, else 1); hid_report_bytes (64 or
// 1024) applies to kHid.
std::unique_ptr<FrameEncoder> make_wire_encoder(WireFraming framing, std::size_t hid_report_bytes);

// The JSON object of one frame (used by the jsonl encoder; exposed for tests).
std::string dot_frame_json(const DotFrame& frame);

}  // namespace pt::fw
