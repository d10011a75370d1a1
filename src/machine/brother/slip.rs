//! SLIP framing (RFC 1055) as AYAB uses it: `C0 payload C0`, with `C0`/`DB` escaped.
//!
//! The decoder is a byte-at-a-time state machine so it can be fed whatever a serial `read`
//! returns; it never fails: a frame with a bad escape or over the length limit is dropped and
//! counted, and decoding resumes at the next END byte.

/// Frame delimiter.
pub const END: u8 = 0xC0;
/// Escape byte.
pub const ESC: u8 = 0xDB;
/// `ESC ESC_END` stands for a payload `END`.
pub const ESC_END: u8 = 0xDC;
/// `ESC ESC_ESC` stands for a payload `ESC`.
pub const ESC_ESC: u8 = 0xDD;

/// Encodes one payload as `END escaped-payload END`.
pub fn encode(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + 4);
    encode_into(payload, &mut out);
    out
}

/// Appends `END escaped-payload END` to `out`.
pub fn encode_into(payload: &[u8], out: &mut Vec<u8>) {
    out.push(END);
    for &b in payload {
        match b {
            END => out.extend_from_slice(&[ESC, ESC_END]),
            ESC => out.extend_from_slice(&[ESC, ESC_ESC]),
            _ => out.push(b),
        }
    }
    out.push(END);
}

/// Counters of what the decoder threw away.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SlipStats {
    /// Frames dropped for an escape byte followed by something other than `DC`/`DD`.
    pub bad_escape: u64,
    /// Frames dropped because their encoded length exceeded the limit.
    pub oversized: u64,
}

/// Streaming SLIP decoder.
#[derive(Debug, Clone)]
pub struct SlipDecoder {
    buf: Vec<u8>,
    /// Encoded bytes of the current frame (the firmware's limit counts encoded bytes).
    encoded_len: usize,
    max_encoded: usize,
    escaped: bool,
    /// The current frame is already known bad: skip to the next END.
    discarding: bool,
    stats: SlipStats,
}

impl SlipDecoder {
    /// A decoder that drops frames longer than `max_encoded` encoded bytes (delimiters excluded).
    pub fn new(max_encoded: usize) -> SlipDecoder {
        SlipDecoder {
            buf: Vec::with_capacity(64),
            encoded_len: 0,
            max_encoded,
            escaped: false,
            discarding: false,
            stats: SlipStats::default(),
        }
    }

    pub fn stats(&self) -> SlipStats {
        self.stats
    }

    /// Feeds bytes; calls `frame` with every complete non-empty payload.
    pub fn push(&mut self, bytes: &[u8], mut frame: impl FnMut(&[u8])) {
        for &b in bytes {
            if b == END {
                if !self.discarding && !self.escaped && !self.buf.is_empty() {
                    frame(&self.buf);
                } else if self.escaped && !self.discarding {
                    // `ESC END`: the frame was cut inside an escape.
                    self.stats.bad_escape += 1;
                }
                self.reset();
                continue;
            }
            if self.discarding {
                continue;
            }
            self.encoded_len += 1;
            if self.encoded_len > self.max_encoded {
                self.stats.oversized += 1;
                self.discarding = true;
                continue;
            }
            if self.escaped {
                self.escaped = false;
                match b {
                    ESC_END => self.buf.push(END),
                    ESC_ESC => self.buf.push(ESC),
                    _ => {
                        self.stats.bad_escape += 1;
                        self.discarding = true;
                    }
                }
            } else if b == ESC {
                self.escaped = true;
            } else {
                self.buf.push(b);
            }
        }
    }

    /// Convenience: feeds bytes and collects the payloads.
    pub fn push_collect(&mut self, bytes: &[u8]) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        self.push(bytes, |f| out.push(f.to_vec()));
        out
    }

    fn reset(&mut self) {
        self.buf.clear();
        self.encoded_len = 0;
        self.escaped = false;
        self.discarding = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn escapes_end_and_esc() {
        assert_eq!(
            encode(&[0x01, END, ESC, 0x02]),
            vec![END, 0x01, ESC, ESC_END, ESC, ESC_ESC, 0x02, END]
        );
    }

    #[test]
    fn empty_frames_are_ignored_and_split_reads_join() {
        let mut d = SlipDecoder::new(256);
        let bytes = [END, END, 0x03, END, END, 0x05, 0x01];
        let mut got = d.push_collect(&bytes[..5]);
        got.extend(d.push_collect(&bytes[5..]));
        got.extend(d.push_collect(&[0x9A, END]));
        assert_eq!(got, vec![vec![0x03], vec![0x05, 0x01, 0x9A]]);
        assert_eq!(d.stats(), SlipStats::default());
    }

    #[test]
    fn bad_escape_drops_only_that_frame() {
        let mut d = SlipDecoder::new(256);
        let got = d.push_collect(&[END, 0x01, ESC, 0x42, 0x02, END, 0x03, END]);
        assert_eq!(got, vec![vec![0x03]]);
        assert_eq!(d.stats().bad_escape, 1);
    }

    #[test]
    fn oversized_frame_is_dropped() {
        let mut d = SlipDecoder::new(63);
        let mut bytes = vec![END];
        bytes.extend(std::iter::repeat_n(0x11, 64));
        bytes.push(END);
        bytes.extend_from_slice(&[0x03, END]);
        assert_eq!(d.push_collect(&bytes), vec![vec![0x03]]);
        assert_eq!(d.stats().oversized, 1);
    }

    proptest! {
        #[test]
        fn round_trip(payload in proptest::collection::vec(any::<u8>(), 1..80)) {
            let mut d = SlipDecoder::new(1024);
            prop_assert_eq!(d.push_collect(&encode(&payload)), vec![payload]);
        }

        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
            let mut d = SlipDecoder::new(63);
            for f in d.push_collect(&bytes) {
                prop_assert!(!f.is_empty());
            }
        }
    }
}
