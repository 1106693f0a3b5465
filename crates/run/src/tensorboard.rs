//! TensorBoard event files, written directly: scalars and images. An image is PNG or
//! GIF bytes — TensorBoard's image dashboard plays an animated GIF, which is how
//! evaluation videos reach it (as Stable-Baselines3's and tensorboardX's video logging
//! do).
//!
//! The format: TFRecord framing (length, masked CRC-32C of the length, the record,
//! masked CRC-32C of the record) around `tensorflow.Event` protocol buffers — the
//! first one `file_version = "brain.Event:2"`, then one `Summary` per value. The
//! handful of fields used are encoded here by hand (field numbers from TensorFlow's
//! `event.proto` and `summary.proto`).

use std::io::{self, Write};

/// Writes TensorBoard events to `W`.
pub struct EventWriter<W: Write> {
    out: W,
}

impl<W: Write> std::fmt::Debug for EventWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EventWriter").finish_non_exhaustive()
    }
}

impl<W: Write> EventWriter<W> {
    /// Starts an event file on `out` (writes the file-version event).
    pub fn new(out: W) -> io::Result<Self> {
        let mut writer = Self { out };
        let mut event = event_header(0);
        field_bytes(&mut event, 3, b"brain.Event:2");
        writer.record(&event)?;
        Ok(writer)
    }

    /// A scalar `value` of `tag` at `step`.
    pub fn scalar(&mut self, tag: &str, step: i64, value: f32) -> io::Result<()> {
        let mut item = Vec::with_capacity(tag.len() + 8);
        field_bytes(&mut item, 1, tag.as_bytes());
        key(&mut item, 2, 5);
        item.extend_from_slice(&value.to_le_bytes());
        self.summary(step, &item)
    }

    /// An image of `tag` at `step`: `encoded` PNG or GIF bytes of a `width × height`
    /// RGB picture.
    pub fn image(
        &mut self,
        tag: &str,
        step: i64,
        (width, height): (usize, usize),
        encoded: &[u8],
    ) -> io::Result<()> {
        let mut image = Vec::with_capacity(encoded.len() + 16);
        field_varint(&mut image, 1, height as u64);
        field_varint(&mut image, 2, width as u64);
        field_varint(&mut image, 3, 3); // colorspace: RGB
        field_bytes(&mut image, 4, encoded);
        let mut item = Vec::with_capacity(image.len() + tag.len() + 8);
        field_bytes(&mut item, 1, tag.as_bytes());
        field_bytes(&mut item, 4, &image);
        self.summary(step, &item)
    }

    /// Flushes the underlying writer.
    pub fn flush(&mut self) -> io::Result<()> {
        self.out.flush()
    }

    /// One event holding a summary with one value (`Summary.Value` bytes).
    fn summary(&mut self, step: i64, value: &[u8]) -> io::Result<()> {
        let mut summary = Vec::with_capacity(value.len() + 4);
        field_bytes(&mut summary, 1, value);
        let mut event = event_header(step);
        field_bytes(&mut event, 5, &summary);
        self.record(&event)
    }

    /// TFRecord framing.
    fn record(&mut self, data: &[u8]) -> io::Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        self.out.write_all(&len)?;
        self.out.write_all(&masked_crc32c(&len).to_le_bytes())?;
        self.out.write_all(data)?;
        self.out.write_all(&masked_crc32c(data).to_le_bytes())
    }
}

/// An event's wall time (now, seconds since the epoch) and `step`.
fn event_header(step: i64) -> Vec<u8> {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let mut event = Vec::with_capacity(32);
    key(&mut event, 1, 1);
    event.extend_from_slice(&wall.to_le_bytes());
    field_varint(&mut event, 2, step as u64);
    event
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A field key: field number and wire type (0 varint, 1 fixed64, 2 bytes, 5 fixed32).
fn key(out: &mut Vec<u8>, field: u64, wire: u64) {
    varint(out, (field << 3) | wire);
}

fn field_varint(out: &mut Vec<u8>, field: u64, v: u64) {
    key(out, field, 0);
    varint(out, v);
}

fn field_bytes(out: &mut Vec<u8>, field: u64, bytes: &[u8]) {
    key(out, field, 2);
    varint(out, bytes.len() as u64);
    out.extend_from_slice(bytes);
}

/// CRC-32C (Castagnoli), bit by bit over a 256-entry table.
fn crc32c(data: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut table = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 {
                    (c >> 1) ^ 0x82F6_3B78
                } else {
                    c >> 1
                };
                k += 1;
            }
            table[i] = c;
            i += 1;
        }
        table
    };
    let mut crc = !0u32;
    for &b in data {
        crc = TABLE[((crc ^ u32::from(b)) & 0xff) as usize] ^ (crc >> 8);
    }
    !crc
}

/// TFRecord's masked CRC.
fn masked_crc32c(data: &[u8]) -> u32 {
    let crc = crc32c(data);
    (crc.rotate_right(15)).wrapping_add(0xa282_ead8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        // The CRC catalogue's check value for CRC-32C.
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
    }

    #[test]
    fn records_are_framed_and_checked() {
        let mut w = EventWriter::new(Vec::new()).unwrap();
        w.scalar("charts/eval_return", 7, 1.5).unwrap();
        w.image("videos/eval", 7, (2, 1), b"GIF89a").unwrap();
        let bytes = w.out;
        let mut at = 0;
        let mut records = Vec::new();
        while at < bytes.len() {
            let len = u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
            let len_crc = u32::from_le_bytes(bytes[at + 8..at + 12].try_into().unwrap());
            assert_eq!(len_crc, masked_crc32c(&bytes[at..at + 8]));
            let data = &bytes[at + 12..at + 12 + len];
            let crc = u32::from_le_bytes(bytes[at + 12 + len..at + 16 + len].try_into().unwrap());
            assert_eq!(crc, masked_crc32c(data));
            records.push(data.to_vec());
            at += 16 + len;
        }
        assert_eq!(records.len(), 3);
        let found = |r: &[u8], s: &[u8]| r.windows(s.len()).any(|w| w == s);
        assert!(found(&records[0], b"brain.Event:2"));
        assert!(found(&records[1], b"charts/eval_return"));
        assert!(found(&records[1], &1.5f32.to_le_bytes()));
        assert!(found(&records[2], b"GIF89a") && found(&records[2], b"videos/eval"));
    }
}
