//! `SampleColumns` and `EstimateColumns` with hand-written `prost::Message`s: prost decodes a
//! packed `repeated double` value by value into a Vec that grows as it goes and encodes it
//! value by value, and a bulk job's columns are megabytes. Here a packed field is read with one
//! reservation and one pass over the bytes, and written a block of values at a time. Anything
//! else on decode (unpacked values, a bad length, a truncated buffer) goes to prost's own
//! routine, which also makes every error prost's. The wire format is the generated one's
//! (`proto/magtensor/v1/magtensor.proto`, `message SampleColumns`, `message EstimateColumns`);
//! `build.rs` points the generated code at the job's own types with `extern_path`, so a
//! columns request is decoded into, and its answer encoded from, the types the job uses.

use prost::bytes::{Buf, BufMut, Bytes};
use prost::encoding::{
    DecodeContext, WireType, bool as pbool, decode_varint, double, encode_key, encode_varint,
    encoded_len_varint, int32, key_len, message, skip_field, uint32, uint64,
};
use prost::{DecodeError, Message};

use crate::doubles::Doubles;
use crate::jobs::Status;
use crate::jobs::columns::{EstimateColumns, IndexedMessage, SampleColumns};

const NAME: &str = "SampleColumns";

impl Message for SampleColumns {
    fn encode_raw(&self, buf: &mut impl BufMut) {
        put_column(1, &self.position_m, buf);
        put_column(2, &self.heading_deg, buf);
        put_column(3, &self.readings_nt, buf);
        put_column(4, &self.attitude_deg, buf);
        put_column(5, &self.line, buf);
        put_column(6, &self.time_s, buf);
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
            4 => (&mut self.attitude_deg, "attitude_deg"),
            5 => (&mut self.line, "line"),
            6 => (&mut self.time_s, "time_s"),
            _ => return skip_field(wire_type, tag, buf, ctx),
        };
        merge_column(field, wire_type, buf, ctx).map_err(|mut e| {
            e.push(NAME, name);
            e
        })
    }

    fn encoded_len(&self) -> usize {
        column_len(1, &self.position_m)
            + column_len(2, &self.heading_deg)
            + column_len(3, &self.readings_nt)
            + column_len(4, &self.attitude_deg)
            + column_len(5, &self.line)
            + column_len(6, &self.time_s)
    }

    fn clear(&mut self) {
        *self = Self::default();
    }
}

/// A column as a packed field: its bytes as they came when it came off the wire.
fn put_column(tag: u32, values: &Doubles, buf: &mut impl BufMut) {
    match values {
        Doubles::Owned(v) => put_doubles(tag, v, buf),
        Doubles::Wire(b) if !b.is_empty() => {
            encode_key(tag, WireType::LengthDelimited, buf);
            encode_varint(b.len() as u64, buf);
            buf.put_slice(b);
        }
        Doubles::Wire(_) => {}
    }
}

fn column_len(tag: u32, values: &Doubles) -> usize {
    match values.len() {
        0 => 0,
        n => key_len(tag) + encoded_len_varint(8 * n as u64) + 8 * n,
    }
}

/// A column's field: the first packed run of a column is kept as the buffer's own bytes (no
/// copy when the buffer is `Bytes`, as a request body is); anything more is appended to owned
/// values.
fn merge_column(
    out: &mut Doubles,
    wire_type: WireType,
    buf: &mut impl Buf,
    ctx: DecodeContext,
) -> Result<(), DecodeError> {
    if out.is_empty()
        && let Some(len) = packed_doubles_len(wire_type, buf)
    {
        // A whole number of doubles: `packed_doubles_len` checked it.
        if let Some(d) = Doubles::from_wire(buf.copy_to_bytes(len)) {
            *out = d;
        }
        return Ok(());
    }
    merge_doubles(out.make_mut(), wire_type, buf, ctx)
}

/// A packed `repeated double` field (nothing when empty, as prost writes it), 64 values to a
/// block.
fn put_doubles(tag: u32, values: &[f64], buf: &mut impl BufMut) {
    if values.is_empty() {
        return;
    }
    encode_key(tag, WireType::LengthDelimited, buf);
    encode_varint(8 * values.len() as u64, buf);
    let mut block = [0u8; 512];
    for chunk in values.chunks(64) {
        for (b, x) in block.chunks_exact_mut(8).zip(chunk) {
            b.copy_from_slice(&x.to_le_bytes());
        }
        buf.put_slice(&block[..8 * chunk.len()]);
    }
}

/// The wire number of a status (`enum EstimateStatus`; each fits one varint byte).
fn status_number(s: Status) -> u8 {
    crate::wire::pb::EstimateStatus::from(s) as u8
}

/// An `IndexedMessage`'s fields: index (uint64, 1) and message (string, 2), proto3 defaults
/// left out.
fn indexed_len(m: &IndexedMessage) -> usize {
    let index = if m.index != 0 {
        key_len(1) + encoded_len_varint(m.index)
    } else {
        0
    };
    let text = if m.message.is_empty() {
        0
    } else {
        key_len(2) + encoded_len_varint(m.message.len() as u64) + m.message.len()
    };
    index + text
}

const ESTIMATES: &str = "EstimateColumns";

impl Message for EstimateColumns {
    fn encode_raw(&self, buf: &mut impl BufMut) {
        if !self.status.is_empty() {
            // Every status number is one byte as a varint.
            encode_key(1, WireType::LengthDelimited, buf);
            encode_varint(self.status.len() as u64, buf);
            let mut block = [0u8; 512];
            for chunk in self.status.chunks(512) {
                for (b, s) in block.iter_mut().zip(chunk) {
                    *b = status_number(*s);
                }
                buf.put_slice(&block[..chunk.len()]);
            }
        }
        put_doubles(2, &self.source_position_m, buf);
        put_doubles(3, &self.moment_am2, buf);
        put_doubles(4, &self.range_m, buf);
        put_doubles(5, &self.tensor_condition_number, buf);
        put_doubles(6, &self.residual_rms_nt, buf);
        put_doubles(7, &self.position_std_m, buf);
        put_doubles(8, &self.moment_std_am2, buf);
        uint32::encode_packed(9, &self.iterations, buf);
        pbool::encode_packed(10, &self.converged, buf);
        for m in &self.messages {
            encode_key(11, WireType::LengthDelimited, buf);
            encode_varint(indexed_len(m) as u64, buf);
            if m.index != 0 {
                prost::encoding::uint64::encode(1, &m.index, buf);
            }
            if !m.message.is_empty() {
                prost::encoding::string::encode(2, &m.message, buf);
            }
        }
        put_doubles(12, &self.position_covariance_m2, buf);
        put_doubles(13, &self.sigma_nt, buf);
        uint32::encode_packed(14, &self.sigma_dof, buf);
        uint32::encode_packed(15, &self.window_samples, buf);
        uint64::encode_packed(16, &self.window_first, buf);
        put_doubles(17, &self.background_nt, buf);
        put_doubles(18, &self.background_std_nt, buf);
        put_doubles(19, &self.drift_nt_per_s, buf);
        put_doubles(20, &self.drift_std_nt_per_s, buf);
        put_doubles(21, &self.chi2, buf);
        uint32::encode_packed(22, &self.dof, buf);
        put_doubles(23, &self.p_value, buf);
    }

    fn merge_field(
        &mut self,
        tag: u32,
        wire_type: WireType,
        buf: &mut impl Buf,
        ctx: DecodeContext,
    ) -> Result<(), DecodeError> {
        let named = |name: &'static str| {
            move |mut e: DecodeError| {
                e.push(ESTIMATES, name);
                e
            }
        };
        let doubles = match tag {
            1 => {
                let mut numbers = vec![];
                int32::merge_repeated(wire_type, &mut numbers, buf, ctx)
                    .map_err(named("status"))?;
                self.status.extend(
                    numbers
                        .into_iter()
                        .map(crate::wire::pb::EstimateStatus::status_of),
                );
                return Ok(());
            }
            2 => (&mut self.source_position_m, "source_position_m"),
            3 => (&mut self.moment_am2, "moment_am2"),
            4 => (&mut self.range_m, "range_m"),
            5 => (&mut self.tensor_condition_number, "tensor_condition_number"),
            6 => (&mut self.residual_rms_nt, "residual_rms_nt"),
            7 => (&mut self.position_std_m, "position_std_m"),
            8 => (&mut self.moment_std_am2, "moment_std_am2"),
            9 => {
                return uint32::merge_repeated(wire_type, &mut self.iterations, buf, ctx)
                    .map_err(named("iterations"));
            }
            10 => {
                return pbool::merge_repeated(wire_type, &mut self.converged, buf, ctx)
                    .map_err(named("converged"));
            }
            11 => {
                let mut m = crate::wire::pb::IndexedMessage::default();
                message::merge(wire_type, &mut m, buf, ctx).map_err(named("messages"))?;
                self.messages.push(IndexedMessage {
                    index: m.index,
                    message: m.message,
                });
                return Ok(());
            }
            12 => (&mut self.position_covariance_m2, "position_covariance_m2"),
            13 => (&mut self.sigma_nt, "sigma_nt"),
            14 => {
                return uint32::merge_repeated(wire_type, &mut self.sigma_dof, buf, ctx)
                    .map_err(named("sigma_dof"));
            }
            15 => {
                return uint32::merge_repeated(wire_type, &mut self.window_samples, buf, ctx)
                    .map_err(named("window_samples"));
            }
            16 => {
                return uint64::merge_repeated(wire_type, &mut self.window_first, buf, ctx)
                    .map_err(named("window_first"));
            }
            17 => (&mut self.background_nt, "background_nt"),
            18 => (&mut self.background_std_nt, "background_std_nt"),
            19 => (&mut self.drift_nt_per_s, "drift_nt_per_s"),
            20 => (&mut self.drift_std_nt_per_s, "drift_std_nt_per_s"),
            21 => (&mut self.chi2, "chi2"),
            22 => {
                return uint32::merge_repeated(wire_type, &mut self.dof, buf, ctx)
                    .map_err(named("dof"));
            }
            23 => (&mut self.p_value, "p_value"),
            _ => return skip_field(wire_type, tag, buf, ctx),
        };
        merge_doubles(doubles.0, wire_type, buf, ctx).map_err(named(doubles.1))
    }

    fn encoded_len(&self) -> usize {
        let status = if self.status.is_empty() {
            0
        } else {
            key_len(1) + encoded_len_varint(self.status.len() as u64) + self.status.len()
        };
        status
            + double::encoded_len_packed(2, &self.source_position_m)
            + double::encoded_len_packed(3, &self.moment_am2)
            + double::encoded_len_packed(4, &self.range_m)
            + double::encoded_len_packed(5, &self.tensor_condition_number)
            + double::encoded_len_packed(6, &self.residual_rms_nt)
            + double::encoded_len_packed(7, &self.position_std_m)
            + double::encoded_len_packed(8, &self.moment_std_am2)
            + uint32::encoded_len_packed(9, &self.iterations)
            + pbool::encoded_len_packed(10, &self.converged)
            + self
                .messages
                .iter()
                .map(|m| {
                    let len = indexed_len(m);
                    key_len(11) + encoded_len_varint(len as u64) + len
                })
                .sum::<usize>()
            + double::encoded_len_packed(12, &self.position_covariance_m2)
            + double::encoded_len_packed(13, &self.sigma_nt)
            + uint32::encoded_len_packed(14, &self.sigma_dof)
            + uint32::encoded_len_packed(15, &self.window_samples)
            + uint64::encoded_len_packed(16, &self.window_first)
            + double::encoded_len_packed(17, &self.background_nt)
            + double::encoded_len_packed(18, &self.background_std_nt)
            + double::encoded_len_packed(19, &self.drift_nt_per_s)
            + double::encoded_len_packed(20, &self.drift_std_nt_per_s)
            + double::encoded_len_packed(21, &self.chi2)
            + uint32::encoded_len_packed(22, &self.dof)
            + double::encoded_len_packed(23, &self.p_value)
    }

    fn clear(&mut self) {
        *self = Self::default();
    }
}

/// A column of doubles as the bytes of its packed field's payload, owned (no copy where the
/// machine is little-endian, as the wire is).
struct LeDoubles(Vec<f64>);

impl AsRef<[u8]> for LeDoubles {
    fn as_ref(&self) -> &[u8] {
        bytemuck::cast_slice(&self.0)
    }
}

/// The packed field `tag` of `values` as body chunks: its key and length, then the values.
fn doubles_chunks(tag: u32, values: Vec<f64>, out: &mut Vec<Bytes>) {
    if values.is_empty() {
        return;
    }
    let mut head = Vec::with_capacity(12);
    encode_key(tag, WireType::LengthDelimited, &mut head);
    encode_varint(8 * values.len() as u64, &mut head);
    out.push(Bytes::from(head));
    if cfg!(target_endian = "little") {
        out.push(Bytes::from_owner(LeDoubles(values)));
    } else {
        let mut v = Vec::with_capacity(8 * values.len());
        for x in &values {
            v.extend_from_slice(&x.to_le_bytes());
        }
        out.push(Bytes::from(v));
    }
}

impl EstimateColumns {
    /// The encoding of `self` as a field `tag` of an enclosing message (key, length, the
    /// message), as body chunks: the columns of doubles are handed over as they are, not
    /// copied. The bytes are exactly `encode_length_delimited`'s after the key.
    pub fn into_field_chunks(self, tag: u32, out: &mut Vec<Bytes>) {
        let mut head = Vec::with_capacity(32);
        encode_key(tag, WireType::LengthDelimited, &mut head);
        encode_varint(self.encoded_len() as u64, &mut head);
        // The status column: small, one byte per sample.
        let rest = EstimateColumns {
            status: self.status,
            ..EstimateColumns::default()
        };
        rest.encode_raw(&mut head);
        out.push(Bytes::from(head));
        doubles_chunks(2, self.source_position_m, out);
        doubles_chunks(3, self.moment_am2, out);
        doubles_chunks(4, self.range_m, out);
        doubles_chunks(5, self.tensor_condition_number, out);
        doubles_chunks(6, self.residual_rms_nt, out);
        doubles_chunks(7, self.position_std_m, out);
        doubles_chunks(8, self.moment_std_am2, out);
        let tail = EstimateColumns {
            iterations: self.iterations,
            converged: self.converged,
            messages: self.messages,
            ..EstimateColumns::default()
        };
        out.push(Bytes::from(tail.encode_to_vec()));
        doubles_chunks(12, self.position_covariance_m2, out);
        doubles_chunks(13, self.sigma_nt, out);
        let tail = EstimateColumns {
            sigma_dof: self.sigma_dof,
            window_samples: self.window_samples,
            window_first: self.window_first,
            ..EstimateColumns::default()
        };
        out.push(Bytes::from(tail.encode_to_vec()));
        doubles_chunks(17, self.background_nt, out);
        doubles_chunks(18, self.background_std_nt, out);
        doubles_chunks(19, self.drift_nt_per_s, out);
        doubles_chunks(20, self.drift_std_nt_per_s, out);
        doubles_chunks(21, self.chi2, out);
        let tail = EstimateColumns {
            dof: self.dof,
            ..EstimateColumns::default()
        };
        out.push(Bytes::from(tail.encode_to_vec()));
        doubles_chunks(23, self.p_value, out);
    }
}

/// A packed run of doubles next in `buf` (a length-delimited field whose length, read from
/// the current chunk, is a whole number of doubles within the buffer): its length in bytes,
/// with the length consumed. Anything else: `None` and nothing consumed (prost's own routine
/// then reads it, or says what is wrong).
fn packed_doubles_len(wire_type: WireType, buf: &mut impl Buf) -> Option<usize> {
    if wire_type != WireType::LengthDelimited {
        return None;
    }
    let mut peek = buf.chunk();
    let before = peek.len();
    let len = decode_varint(&mut peek).ok()?;
    let header = before - peek.len();
    let body = buf.remaining() - header;
    if len % 8 != 0 || len > body as u64 {
        return None;
    }
    buf.advance(header);
    Some(len as usize)
}

/// Append a `repeated double` field's values to `out`.
fn merge_doubles(
    out: &mut Vec<f64>,
    wire_type: WireType,
    buf: &mut impl Buf,
    ctx: DecodeContext,
) -> Result<(), DecodeError> {
    if let Some(len) = packed_doubles_len(wire_type, buf) {
        read_doubles(out, buf, len);
        return Ok(());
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
        double::encode_packed(1, &c.position_m.to_vec(), &mut v);
        double::encode_packed(2, &c.heading_deg.to_vec(), &mut v);
        double::encode_packed(3, &c.readings_nt.to_vec(), &mut v);
        double::encode_packed(4, &c.attitude_deg.to_vec(), &mut v);
        double::encode_packed(5, &c.line.to_vec(), &mut v);
        double::encode_packed(6, &c.time_s.to_vec(), &mut v);
        v
    }

    fn columns(n: usize) -> SampleColumns {
        let x = |i: usize| (i as f64).sin() * 1e4 - 0.5;
        SampleColumns {
            position_m: (0..3 * n).map(x).collect(),
            heading_deg: (0..n).map(|i| x(i + 7)).collect(),
            readings_nt: (0..12 * n).map(|i| x(i + 11)).collect(),
            // Not a valid request (both angle columns), but every field of the codec.
            attitude_deg: (0..3 * n).map(|i| x(i + 5)).collect(),
            line: (0..n).map(|i| (i / 3) as f64).collect(),
            time_s: (0..n).map(|i| x(i + 3)).collect(),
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
        // Unpacked: each value its own fixed64 field; and a packed field given twice appends
        // (the packed run after the unpacked values, and one packed run after another).
        let h = c.heading_deg.to_vec();
        let mut v = vec![];
        for x in &h {
            double::encode(2, x, &mut v);
        }
        double::encode_packed(2, &h, &mut v);
        let d = SampleColumns::decode(v.as_slice()).unwrap();
        assert_eq!(d.heading_deg.to_vec(), [h.clone(), h.clone()].concat());
        let mut v = vec![];
        double::encode_packed(2, &h, &mut v);
        double::encode_packed(2, &h[..2], &mut v);
        let d = SampleColumns::decode(Bytes::from(v)).unwrap();
        assert_eq!(d.heading_deg.to_vec(), [&h[..], &h[..2]].concat());
    }

    #[test]
    fn a_packed_column_decoded_from_bytes_stays_in_them() {
        let c = columns(50);
        let body = Bytes::from(reference(&c));
        let d = SampleColumns::decode(body.clone()).unwrap();
        assert_eq!(d, c);
        let Doubles::Wire(r) = &d.readings_nt else {
            panic!("readings copied out of the body");
        };
        // The same memory as the body's, at the column's place in it.
        let at = r.as_ptr() as usize - body.as_ptr() as usize;
        assert_eq!(&body[at..at + r.len()], &r[..]);
        assert_eq!(r.len(), 8 * 12 * 50);
        // Encoded again, the bytes are the same.
        assert_eq!(d.encode_to_vec(), body);
    }

    #[test]
    fn bad_lengths_and_truncation_are_prosts_errors() {
        let c = columns(3);
        let bytes = reference(&c);
        // Field boundaries: a cut there is a shorter valid message, anywhere else an error.
        let ends: Vec<usize> = [
            column_len(1, &c.position_m),
            column_len(2, &c.heading_deg),
            column_len(3, &c.readings_nt),
            column_len(4, &c.attitude_deg),
            column_len(5, &c.line),
        ]
        .iter()
        .scan(0, |end, len| {
            *end += len;
            Some(*end)
        })
        .collect();
        for cut in 1..bytes.len() {
            let r = SampleColumns::decode(&bytes[..cut]);
            assert_eq!(r.is_ok(), ends.contains(&cut), "cut at {cut}");
        }
        // A packed length that is not a multiple of 8.
        let bad = [0x0a, 0x03, 1, 2, 3];
        assert!(SampleColumns::decode(bad.as_slice()).is_err());
        // A length past the end.
        let past = [0x0a, 0x10, 0, 0, 0, 0, 0, 0, 0, 0];
        assert!(SampleColumns::decode(past.as_slice()).is_err());
        // An unknown field is skipped.
        let mut v = vec![0x38, 0x05];
        v.extend(reference(&columns(2)));
        assert_eq!(SampleColumns::decode(v.as_slice()).unwrap(), columns(2));
    }

    fn estimates(n: usize, nonlinear: bool) -> EstimateColumns {
        let x = |i: usize| (i as f64).cos() * 1e3 + 0.25;
        let per = |k: usize| if nonlinear { k * n } else { 0 };
        EstimateColumns {
            status: (0..n)
                .map(|i| {
                    [
                        Status::Ok,
                        Status::Singular,
                        Status::Failed,
                        Status::Uncertain,
                        Status::Inconsistent,
                    ][i % 5]
                })
                .collect(),
            source_position_m: (0..3 * n).map(x).collect(),
            moment_am2: (0..3 * n).map(|i| x(i + 1)).collect(),
            range_m: (0..n).map(|i| x(i + 2)).collect(),
            tensor_condition_number: (0..n).map(|i| x(i + 3)).collect(),
            residual_rms_nt: (0..n)
                .map(|i| if i % 4 == 1 { f64::NAN } else { x(i + 4) })
                .collect(),
            position_std_m: (0..per(3)).map(|i| x(i + 5)).collect(),
            moment_std_am2: (0..per(3)).map(|i| x(i + 6)).collect(),
            iterations: (0..per(1)).map(|i| i as u32 % 7).collect(),
            converged: (0..per(1)).map(|i| i % 5 != 0).collect(),
            messages: (0..n)
                .filter(|i| i % 3 != 0)
                .map(|i| IndexedMessage {
                    index: i as u64,
                    message: if i % 6 == 5 {
                        String::new()
                    } else {
                        format!("why {i}")
                    },
                })
                .collect(),
            position_covariance_m2: (0..3 * per(3)).map(|i| x(i + 8)).collect(),
            sigma_nt: (0..per(1)).map(|i| x(i + 9)).collect(),
            sigma_dof: (0..per(1)).map(|i| (i % 3) as u32 * 6).collect(),
            // The window columns ride with the nonlinear ones here: every field of the codec.
            window_samples: (0..per(1)).map(|i| (i % 50) as u32).collect(),
            window_first: (0..per(1)).map(|i| (i as u64) << 33).collect(),
            background_nt: (0..per(3)).map(|i| x(i + 10)).collect(),
            background_std_nt: (0..per(3)).map(|i| x(i + 11)).collect(),
            drift_nt_per_s: (0..per(3)).map(|i| x(i + 12)).collect(),
            drift_std_nt_per_s: (0..per(3)).map(|i| x(i + 13)).collect(),
            chi2: (0..per(1)).map(|i| x(i + 14)).collect(),
            dof: (0..per(1)).map(|i| (i % 9) as u32 * 12).collect(),
            p_value: (0..per(1)).map(|i| x(i + 15)).collect(),
        }
    }

    /// What prost's generated code writes for the .proto's `EstimateColumns`: its own encoders,
    /// field by field (packed, proto3 defaults left out).
    fn estimates_reference(c: &EstimateColumns) -> Vec<u8> {
        let mut v = vec![];
        // The numbers of `enum EstimateStatus` in the .proto.
        let number = |s: &Status| match s {
            Status::Ok => 1,
            Status::Singular => 2,
            Status::Failed => 3,
            Status::Uncertain => 4,
            Status::Inconsistent => 5,
        };
        let numbers: Vec<i32> = c.status.iter().map(number).collect();
        int32::encode_packed(1, &numbers, &mut v);
        double::encode_packed(2, &c.source_position_m, &mut v);
        double::encode_packed(3, &c.moment_am2, &mut v);
        double::encode_packed(4, &c.range_m, &mut v);
        double::encode_packed(5, &c.tensor_condition_number, &mut v);
        double::encode_packed(6, &c.residual_rms_nt, &mut v);
        double::encode_packed(7, &c.position_std_m, &mut v);
        double::encode_packed(8, &c.moment_std_am2, &mut v);
        uint32::encode_packed(9, &c.iterations, &mut v);
        pbool::encode_packed(10, &c.converged, &mut v);
        for m in &c.messages {
            let pm = crate::wire::pb::IndexedMessage {
                index: m.index,
                message: m.message.clone(),
            };
            message::encode(11, &pm, &mut v);
        }
        double::encode_packed(12, &c.position_covariance_m2, &mut v);
        double::encode_packed(13, &c.sigma_nt, &mut v);
        uint32::encode_packed(14, &c.sigma_dof, &mut v);
        uint32::encode_packed(15, &c.window_samples, &mut v);
        uint64::encode_packed(16, &c.window_first, &mut v);
        double::encode_packed(17, &c.background_nt, &mut v);
        double::encode_packed(18, &c.background_std_nt, &mut v);
        double::encode_packed(19, &c.drift_nt_per_s, &mut v);
        double::encode_packed(20, &c.drift_std_nt_per_s, &mut v);
        double::encode_packed(21, &c.chi2, &mut v);
        uint32::encode_packed(22, &c.dof, &mut v);
        double::encode_packed(23, &c.p_value, &mut v);
        v
    }

    /// NaN-aware equality of two estimate columns (the bits of every double).
    fn same(a: &EstimateColumns, b: &EstimateColumns) -> bool {
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let doubles = |c: &EstimateColumns| {
            [
                bits(&c.source_position_m),
                bits(&c.moment_am2),
                bits(&c.range_m),
                bits(&c.tensor_condition_number),
                bits(&c.residual_rms_nt),
                bits(&c.position_std_m),
                bits(&c.moment_std_am2),
                bits(&c.position_covariance_m2),
                bits(&c.sigma_nt),
                bits(&c.background_nt),
                bits(&c.background_std_nt),
                bits(&c.drift_nt_per_s),
                bits(&c.drift_std_nt_per_s),
                bits(&c.chi2),
                bits(&c.p_value),
            ]
        };
        a.status == b.status
            && doubles(a) == doubles(b)
            && a.iterations == b.iterations
            && a.converged == b.converged
            && a.messages == b.messages
            && a.sigma_dof == b.sigma_dof
            && a.window_samples == b.window_samples
            && a.window_first == b.window_first
            && a.dof == b.dof
    }

    #[test]
    fn estimate_columns_encode_as_prost_does_and_decode_back() {
        for (n, nonlinear) in [(0, false), (1, false), (600, false), (200, true)] {
            let c = estimates(n, nonlinear);
            let bytes = estimates_reference(&c);
            assert_eq!(c.encode_to_vec(), bytes, "{n} {nonlinear}");
            assert_eq!(c.encoded_len(), bytes.len());
            let back = EstimateColumns::decode(bytes.as_slice()).unwrap();
            assert!(same(&back, &c), "{n} {nonlinear}");
            // Split anywhere: the same columns.
            for at in [1, bytes.len() / 3, bytes.len().saturating_sub(5)] {
                if at == 0 || at >= bytes.len() {
                    continue;
                }
                let (a, b) = bytes.split_at(at);
                assert!(same(&EstimateColumns::decode(a.chain(b)).unwrap(), &c));
            }
        }
    }

    #[test]
    fn unknown_statuses_are_failed_and_bad_estimate_columns_are_errors() {
        let mut v = vec![];
        int32::encode_packed(1, &[0, 1, 2, 3, 4, 5, 9], &mut v);
        let c = EstimateColumns::decode(v.as_slice()).unwrap();
        use Status::*;
        assert_eq!(
            c.status,
            [
                Failed,
                Ok,
                Singular,
                Failed,
                Uncertain,
                Inconsistent,
                Failed
            ]
        );
        let bytes = estimates_reference(&estimates(4, true));
        let errors = (1..bytes.len())
            .filter(|cut| EstimateColumns::decode(&bytes[..*cut]).is_err())
            .count();
        // Only a cut at a field's end is a (shorter) valid message: 13 columns and 2 messages,
        // then the 6 window columns and the 3 of χ².
        assert_eq!(errors, bytes.len() - 1 - 23);
        let e = EstimateColumns::decode([0x12, 0x03, 1, 2, 3].as_slice()).unwrap_err();
        assert!(e.to_string().contains("source_position_m"), "{e}");
    }

    use proptest::prelude::*;

    /// Any double, NaNs and infinities included (by their bits).
    fn any_f64() -> impl Strategy<Value = f64> {
        any::<u64>().prop_map(f64::from_bits)
    }

    fn column(max: usize) -> impl Strategy<Value = Vec<f64>> {
        prop::collection::vec(any_f64(), 0..max)
    }

    fn bits(v: &[f64]) -> Vec<u64> {
        v.iter().map(|x| x.to_bits()).collect()
    }

    fn estimate_columns() -> impl Strategy<Value = EstimateColumns> {
        let status = prop::sample::select(vec![
            Status::Ok,
            Status::Uncertain,
            Status::Singular,
            Status::Failed,
            Status::Inconsistent,
        ]);
        (
            prop::collection::vec(status, 0..40),
            [column(120), column(120), column(40), column(40)],
            [column(40), column(120), column(120)],
            prop::collection::vec(any::<u32>(), 0..40),
            prop::collection::vec(any::<bool>(), 0..40),
            prop::collection::vec((any::<u64>(), "[a-z é]{0,12}"), 0..8),
            (
                column(360),
                column(40),
                prop::collection::vec(any::<u32>(), 0..40),
            ),
            (
                prop::collection::vec(any::<u32>(), 0..40),
                prop::collection::vec(any::<u64>(), 0..40),
                [column(120), column(120), column(120), column(120)],
            ),
            (
                column(40),
                prop::collection::vec(any::<u32>(), 0..40),
                column(40),
            ),
        )
            .prop_map(
                |(
                    status,
                    a,
                    b,
                    iterations,
                    converged,
                    messages,
                    (cov, sigma, dof),
                    (ws, wf, w),
                    (chi2, chi_dof, p_value),
                )| {
                    let [
                        background_nt,
                        background_std_nt,
                        drift_nt_per_s,
                        drift_std_nt_per_s,
                    ] = w;
                    let [
                        source_position_m,
                        moment_am2,
                        range_m,
                        tensor_condition_number,
                    ] = a;
                    let [residual_rms_nt, position_std_m, moment_std_am2] = b;
                    EstimateColumns {
                        status,
                        source_position_m,
                        moment_am2,
                        range_m,
                        tensor_condition_number,
                        residual_rms_nt,
                        position_std_m,
                        moment_std_am2,
                        iterations,
                        converged,
                        messages: messages
                            .into_iter()
                            .map(|(index, message)| IndexedMessage { index, message })
                            .collect(),
                        position_covariance_m2: cov,
                        sigma_nt: sigma,
                        sigma_dof: dof,
                        window_samples: ws,
                        window_first: wf,
                        background_nt,
                        background_std_nt,
                        drift_nt_per_s,
                        drift_std_nt_per_s,
                        chi2,
                        dof: chi_dof,
                        p_value,
                    }
                },
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(500))]
        /// The plain path is prost's own packed encoders and decoders; the codec must give the
        /// same bytes and the same values (by their bits), whatever the numbers, the lengths
        /// and the place where the buffer is split.
        #[test]
        fn sample_columns_are_prosts_encoding_whatever_the_values(
            p in column(300), h in column(100), r in column(1200), att in column(300),
            line in column(100), t in column(100), at in any::<prop::sample::Index>()
        ) {
            let c = SampleColumns {
                position_m: p.clone().into(),
                heading_deg: h.clone().into(),
                readings_nt: r.clone().into(),
                attitude_deg: att.clone().into(),
                line: line.clone().into(),
                time_s: t.clone().into(),
            };
            let bytes = reference(&c);
            prop_assert_eq!(c.encode_to_vec(), bytes.clone());
            prop_assert_eq!(c.encoded_len(), bytes.len());
            let whole = SampleColumns::decode(Bytes::from(bytes.clone())).expect("decodes");
            let split_at = at.index(bytes.len() + 1);
            let (a, b) = bytes.split_at(split_at);
            let split = SampleColumns::decode(a.chain(b)).expect("decodes split");
            for d in [whole, split] {
                prop_assert_eq!(bits(&d.position_m.to_vec()), bits(&p));
                prop_assert_eq!(bits(&d.heading_deg.to_vec()), bits(&h));
                prop_assert_eq!(bits(&d.readings_nt.to_vec()), bits(&r));
                prop_assert_eq!(bits(&d.attitude_deg.to_vec()), bits(&att));
                prop_assert_eq!(bits(&d.line.to_vec()), bits(&line));
                prop_assert_eq!(bits(&d.time_s.to_vec()), bits(&t));
            }
        }

        #[test]
        fn estimate_columns_are_prosts_encoding_whatever_the_values(c in estimate_columns()) {
            let bytes = estimates_reference(&c);
            prop_assert_eq!(c.encode_to_vec(), bytes.clone());
            prop_assert_eq!(c.encoded_len(), bytes.len());
            prop_assert!(same(&EstimateColumns::decode(bytes.as_slice()).expect("decodes"), &c));
            let mut expect = vec![];
            message::encode(3, &c, &mut expect);
            let mut chunks = vec![];
            c.into_field_chunks(3, &mut chunks);
            prop_assert_eq!(chunks.concat(), expect);
        }
    }

    #[test]
    fn estimate_columns_as_chunks_are_their_encoding() {
        for (n, nonlinear) in [(0, false), (3, false), (500, true)] {
            let c = estimates(n, nonlinear);
            let mut expect = vec![];
            message::encode(3, &c, &mut expect);
            let mut chunks = vec![Bytes::from_static(b"\x10\x01")];
            c.clone().into_field_chunks(3, &mut chunks);
            let got: Vec<u8> = chunks.concat();
            assert_eq!(got[..2], [0x10, 0x01]);
            assert_eq!(got[2..], expect[..], "{n} {nonlinear}");
        }
    }
}
