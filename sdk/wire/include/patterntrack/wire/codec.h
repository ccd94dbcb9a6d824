// Encode any wire message to bytes and decode bytes into a typed message.
//
// One message is what a UDP datagram carries; the same bytes go unchanged onto stream
// links (the header's magic, length and CRC-16 make it self-framing, see stream.h).
// Inputs/outputs: in-memory messages in SI units (messages.h) <-> little-endian bytes as
// specified in sdk/wire/PROTOCOL.md. Decoding never throws and never allocates more
// than the (bounded) message it was given; every malformed input gives an Error.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "patterntrack/wire/messages.h"

namespace pt::wire {

// Appends one complete message (header, payload, CRC) to `out`. The message carries no
// auth trailer; sign host -> module messages with AuthSigner::encode (auth.h).
// Returns kOutOfRange for values the wire cannot carry (`out` is then left unchanged).
Error encode(uint64_t module_id, const Payload& payload, std::vector<uint8_t>& out);
// Shorthands for the firmware: module id taken from the frame.
Error encode_dot_frame(const DotFrame& frame, std::vector<uint8_t>& out);

struct DecodeResult {
  Error error = Error::kOk;
  Message message;  // valid only when error == kOk
  bool ok() const { return error == Error::kOk; }
};

// Decodes exactly one message occupying all `size` bytes (a datagram, or a message the
// deframer returned). Checks magic, version, lengths, both CRCs, counts and reserved
// fields. An auth trailer is parsed but not verified (AuthVerifier does that).
DecodeResult decode(const uint8_t* data, std::size_t size);
inline DecodeResult decode(const std::vector<uint8_t>& bytes) {
  return decode(bytes.data(), bytes.size());
}

// Header fields read without decoding the payload (used by the deframer and links).
struct HeaderView {
  uint8_t version = 0;
  uint8_t type = 0;
  uint8_t flags = 0;
  uint16_t payload_len = 0;
  uint64_t module_id = 0;
  std::size_t message_bytes = 0;  // header + payload + auth trailer + CRC
};
// Needs kHeaderBytes; checks magic, header CRC-16 and length limits (not the version).
Error parse_header(const uint8_t* data, std::size_t size, HeaderView& out);

// Bytes on the wire of a dot frame with n dots (header through CRC), without a lock label.
constexpr std::size_t dot_frame_message_bytes(std::size_t n) {
  return kHeaderBytes + kDotFrameFixedBytes + n * kDotBytes + kCrcBytes;
}
// The same frame with a lock label of `bands` bands (version 2).
constexpr std::size_t labelled_dot_frame_message_bytes(std::size_t n, std::size_t bands) {
  return dot_frame_message_bytes(n) + kLockLabelBytes + bands * kLockBandBytes;
}

}  // namespace pt::wire
