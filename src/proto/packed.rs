//! `SampleColumns` with a hand-written `prost::Message`: prost decodes a packed
//! `repeated double` value by value into a Vec that grows as it goes, and a bulk job's
//! columns are megabytes. Here a packed field is read with one reservation and one pass over
//! the bytes. Anything else (unpacked values, a bad length, a truncated buffer) goes to prost's
//! own routine, which also makes every error prost's. The wire format is the generated one's
//! (`proto/magtensor/v1/magtensor.proto`, `message SampleColumns`); `build.rs` points the
//! generated code here with `extern_path`.

use prost::bytes::{Buf, BufMut};
use prost::encoding::{DecodeContext, WireType, decode_varint, double, skip_field};
use prost::{DecodeError, Message};

/// Samples as flat columns (see the .proto): 3 doubles per sample for `position_m`, 1 for
/// `heading_deg`, 12 for `readings_nt`.
#[derive(Clone, PartialEq, Default, Debug)]
pub struct SampleColumns {
    pub position_m: Vec<f64>,
    pub heading_deg: Vec<f64>,
    pub readings_nt: Vec<f64>,
}

const NAME: &str = "SampleColumns";

impl Message for SampleColumns {
    fn encode_raw(&self, buf: &mut impl BufMut) {
        double::encode_packed(1, &self.position_m, buf);
        double::encode_packed(2, &self.heading_deg, buf);
        double::encode_packed(3, &self.readings_nt, buf);
    }

    fn merge_field(
        &mut self,
        tag: u32,
        wire_type: WireType,
        buf: &mut impl Buf,
        ctx: DecodeContext,
    ) -> Result<(), DecodeError> {
        let (field, name) = match tag {
            1 => (&mut self.position_m, "position_m"),
            2 => (&mut self.heading_deg, "heading_deg"),
            3 => (&mut self.readings_nt, "readings_nt"),
            _ => return skip_field(wire_type, tag, buf, ctx),
        };
        merge_doubles(field, wire_type, buf, ctx).map_err(|mut e| {
            e.push(NAME, name);
            e
        })
    }

    fn encoded_len(&self) -> usize {
        double::encoded_len_packed(1, &self.position_m)
            + double::encoded_len_packed(2, &self.heading_deg)
            + double::encoded_len_packed(3, &self.readings_nt)
    }

    fn clear(&mut self) {
        self.position_m.clear();
        self.heading_deg.clear();
        self.readings_nt.clear();
    }
}

/// Append a `repeated double` field's values to `out`.
fn merge_doubles(
    out: &mut Vec<f64>,
    wire_type: WireType,
    buf: &mut impl Buf,
    ctx: DecodeContext,
) -> Result<(), DecodeError> {
    if wire_type == WireType::LengthDelimited {
        // Peek at the length in the current chunk without consuming it.
        let mut peek = buf.chunk();
        let before = peek.len();
        if let Ok(len) = decode_varint(&mut peek) {
            let header = before - peek.len();
            let body = buf.remaining() - header;
            if len % 8 == 0 && len <= body as u64 {
                buf.advance(header);
                read_doubles(out, buf, len as usize);
                return Ok(());
            }
        }
    }
    double::merge_repeated(wire_type, out, buf, ctx)
}

/// `len` bytes (a multiple of 8, at most `buf.remaining()`) of little-endian doubles.
fn read_doubles(out: &mut Vec<f64>, buf: &mut impl Buf, len: usize) {
    out.reserve(len / 8);
    let mut left = len;
    while left > 0 {
        let chunk = buf.chunk();
        let whole = chunk.len().min(left) / 8 * 8;
        if whole == 0 {
            // A value split across the buffer's chunks.
            out.push(buf.get_f64_le());
            left -= 8;
            continue;
        }
        out.extend(chunk[..whole].chunks_exact(8).map(|b| {
            let mut a = [0u8; 8];
            a.copy_from_slice(b);
            f64::from_le_bytes(a)
        }));
        buf.advance(whole);
        left -= whole;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The encoding prost generates for the .proto's message, written field by field with
    /// prost's own encoders (packed).
    fn reference(c: &SampleColumns) -> Vec<u8> {
        let mut v = vec![];
        double::encode_packed(1, &c.position_m, &mut v);
        double::encode_packed(2, &c.heading_deg, &mut v);
        double::encode_packed(3, &c.readings_nt, &mut v);
        v
    }

    fn columns(n: usize) -> SampleColumns {
        let x = |i: usize| (i as f64).sin() * 1e4 - 0.5;
        SampleColumns {
            position_m: (0..3 * n).map(x).collect(),
            heading_deg: (0..n).map(|i| x(i + 7)).collect(),
            readings_nt: (0..12 * n).map(|i| x(i + 11)).collect(),
        }
    }

    #[test]
    fn packed_fields_decode_to_the_values_prost_encoded() {
        let c = columns(1000);
        let bytes = reference(&c);
        assert_eq!(c.encode_to_vec(), bytes);
        assert_eq!(c.encoded_len(), bytes.len());
        assert_eq!(SampleColumns::decode(bytes.as_slice()).unwrap(), c);
    }

    #[test]
    fn values_split_across_chunks_and_unpacked_values_decode_too() {
        let c = columns(5);
        let bytes = reference(&c);
        // Split in the middle of a double of `readings_nt`.
        for at in [3, 17, bytes.len() - 13] {
            let (a, b) = bytes.split_at(at);
            assert_eq!(
                SampleColumns::decode(a.chain(b)).unwrap(),
                c,
                "split at {at}"
            );
        }
        // Unpacked: each value its own fixed64 field; and a packed field given twice appends.
        let mut v = vec![];
        for x in &c.heading_deg {
            double::encode(2, x, &mut v);
        }
        double::encode_packed(2, &c.heading_deg, &mut v);
        let d = SampleColumns::decode(v.as_slice()).unwrap();
        assert_eq!(
            d.heading_deg,
            [c.heading_deg.clone(), c.heading_deg].concat()
        );
    }

    #[test]
    fn bad_lengths_and_truncation_are_prosts_errors() {
        let c = columns(3);
        let bytes = reference(&c);
        // Field boundaries: a cut there is a shorter valid message, anywhere else an error.
        let first = double::encoded_len_packed(1, &c.position_m);
        let second = first + double::encoded_len_packed(2, &c.heading_deg);
        for cut in 1..bytes.len() {
            let r = SampleColumns::decode(&bytes[..cut]);
            assert_eq!(r.is_ok(), cut == first || cut == second, "cut at {cut}");
        }
        // A packed length that is not a multiple of 8.
        let bad = [0x0a, 0x03, 1, 2, 3];
        assert!(SampleColumns::decode(bad.as_slice()).is_err());
        // A length past the end.
        let past = [0x0a, 0x10, 0, 0, 0, 0, 0, 0, 0, 0];
        assert!(SampleColumns::decode(past.as_slice()).is_err());
        // An unknown field is skipped.
        let mut v = vec![0x20, 0x05];
        v.extend(reference(&columns(2)));
        assert_eq!(SampleColumns::decode(v.as_slice()).unwrap(), columns(2));
    }
}
