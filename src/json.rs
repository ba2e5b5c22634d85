//! JSON of large arrays on every core: a body's array parsed in parallel runs
//! ([`parse_runs`]), an answer's array encoded in parallel chunks ([`array_chunks`]).
//!
//! A large JSON body whose bulk is one array (a localize job's `samples`) is parsed on every
//! core: the array is cut into runs of whole elements, serde_json parses each run on its own,
//! and the rest of the object is parsed with an empty array in the array's place.
//!
//! The structure is scanned exactly outside the array (strings and nesting tracked), and inside
//! it only near the cuts: a cut is made at the first `}` `,` `{` (whitespace allowed) after
//! every `CUT_BYTES` of the array, and the array's end is found by an exact scan of the last
//! run alone. A cut in the wrong place (inside a string that holds `},{`) cannot change the
//! answer: a value is only accepted when every run parses whole as a list of elements and the
//! rest parses too. By induction from the array's first element, each run's elements are then
//! exactly the ones serde_json reads serially from that place, and the byte after each is the
//! comma (or, after the last, the `]`) the cut says; so the whole body is valid JSON with that
//! value. Anything else (the key spelled with escapes, a duplicate key, a run or the rest that
//! does not parse) gives `None` and the caller parses the body serially, which also gives the
//! error its pointer. Accepting here therefore means serde_json accepts the same body
//! serially, with the same value.

use rayon::prelude::*;
use serde::de::DeserializeOwned;

/// Bytes of the array per run parsed by one task (about 1,600 localize samples).
const CUT_BYTES: usize = 512 << 10;
/// A worker's run buffer is kept up to this size between bodies.
const MAX_KEPT_BUFFER: usize = 4 << 20;

thread_local! {
    static RUN_BUFFER: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Where the array under the top-level `key` is: `open` is its `[`, `close` its `]`, and
/// `cuts[i]` the index of the comma that ends run `i`.
#[derive(Debug, PartialEq)]
struct Layout {
    open: usize,
    close: usize,
    cuts: Vec<usize>,
    /// Bytes per element of the last run (which was scanned element by element).
    element_bytes: usize,
}

fn skip_ws(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && matches!(b[i], b' ' | b'\n' | b'\r' | b'\t') {
        i += 1;
    }
    i
}

/// `b[i]` is a `"`: the index after the closing quote.
fn skip_string(b: &[u8], i: usize) -> Option<usize> {
    let mut j = i + 1;
    loop {
        let k = j + memchr::memchr2(b'"', b'\\', b.get(j..)?)?;
        if b[k] == b'"' {
            return Some(k + 1);
        }
        j = k + 2;
    }
}

/// `b[i]` is a `{`: the index after its matching `}`. Only braces and strings are looked at
/// (memchr's vector search jumps over the numbers); brackets inside are serde_json's to check.
fn skip_object(b: &[u8], i: usize) -> Option<usize> {
    let mut depth = 0usize;
    let mut j = i;
    loop {
        let k = j + memchr::memchr3(b'"', b'{', b'}', b.get(j..)?)?;
        match b[k] {
            b'"' => j = skip_string(b, k)?,
            b'{' => {
                depth += 1;
                j = k + 1;
            }
            _ => {
                depth -= 1;
                j = k + 1;
                if depth == 0 {
                    return Some(j);
                }
            }
        }
    }
}

/// Skip one value starting at `i` (not whitespace): the index after it. Scalars end at the
/// next delimiter; their spelling is serde_json's to check.
fn skip_value(b: &[u8], i: usize) -> Option<usize> {
    match b.get(i)? {
        b'"' => skip_string(b, i),
        b'{' | b'[' => {
            let mut depth = 0usize;
            let mut j = i;
            while j < b.len() {
                match b[j] {
                    b'"' => {
                        j = skip_string(b, j)?;
                        continue;
                    }
                    b'{' | b'[' => depth += 1,
                    b'}' | b']' => {
                        depth -= 1;
                        if depth == 0 {
                            return Some(j + 1);
                        }
                    }
                    _ => {}
                }
                j += 1;
            }
            None
        }
        _ => {
            let mut j = i;
            while j < b.len() && !matches!(b[j], b',' | b'}' | b']' | b' ' | b'\n' | b'\r' | b'\t')
            {
                j += 1;
            }
            Some(j)
        }
    }
}

/// The first `}` at or after `from` followed by a comma and a `{` (whitespace allowed around
/// the comma): the comma's index. A place to cut an array of objects between two elements.
fn next_cut(b: &[u8], from: usize) -> Option<usize> {
    let mut i = from;
    loop {
        let k = i + memchr::memchr(b'}', b.get(i..)?)?;
        let comma = skip_ws(b, k + 1);
        if b.get(comma) == Some(&b',') && b.get(skip_ws(b, comma + 1)) == Some(&b'{') {
            return Some(comma);
        }
        i = k + 1;
    }
}

/// The array at `b[open]` (a `[`) of objects: its closing bracket and the run cuts, one after
/// every `cut_bytes` of it. Only the last run is scanned element by element (for the `]`); an
/// element there that is not an object gives `None` (the serial parse will say what is wrong).
fn cut_array(b: &[u8], open: usize, cut_bytes: usize) -> Option<(usize, Vec<usize>, usize)> {
    let mut cuts: Vec<usize> = Vec::new();
    let mut at = open + 1 + cut_bytes;
    while at < b.len() {
        let Some(c) = next_cut(b, at) else { break };
        cuts.push(c);
        at = c + cut_bytes;
    }
    // The end: element by element from the last cut, until the `]`. (If that cut is not
    // between two elements, this fails or the runs do not parse: the serial parse follows.)
    let start = cuts.last().map_or(open + 1, |c| c + 1);
    let mut i = skip_ws(b, start);
    if cuts.is_empty() && b.get(i) == Some(&b']') {
        return Some((i, cuts, 1));
    }
    let mut elements = 0;
    loop {
        if b.get(i) != Some(&b'{') {
            return None;
        }
        i = skip_ws(b, skip_object(b, i)?);
        elements += 1;
        match b.get(i)? {
            b',' => i = skip_ws(b, i + 1),
            b']' => return Some((i, cuts, ((i - start) / elements).max(1))),
            _ => return None,
        }
    }
}

/// Find the array under the top-level `key` of the object `b`, cut every `cut_bytes`.
fn layout(b: &[u8], key: &[u8], cut_bytes: usize) -> Option<Layout> {
    let mut i = skip_ws(b, 0);
    if b.get(i) != Some(&b'{') {
        return None;
    }
    i += 1;
    let mut found = None;
    loop {
        i = skip_ws(b, i);
        match b.get(i)? {
            b'}' => return found,
            b'"' => {}
            _ => return None,
        }
        let end = skip_string(b, i)?;
        let name = &b[i + 1..end - 1];
        if name.contains(&b'\\') {
            return None;
        }
        i = skip_ws(b, end);
        if b.get(i) != Some(&b':') {
            return None;
        }
        i = skip_ws(b, i + 1);
        if name == key {
            if found.is_some() || b.get(i) != Some(&b'[') {
                return None;
            }
            let (close, cuts, element_bytes) = cut_array(b, i, cut_bytes)?;
            found = Some(Layout {
                open: i,
                close,
                cuts,
                element_bytes,
            });
            i = close + 1;
        } else {
            i = skip_value(b, i)?;
        }
        i = skip_ws(b, i);
        match b.get(i)? {
            b',' => i += 1,
            b'}' => return found,
            _ => return None,
        }
    }
}

/// Parse `b`, an object of type `T` whose array under `key` holds `E`s, on every core: the value
/// parsed from the rest (the array empty) and the array's elements in runs, in order. `None`:
/// parse it serially.
pub fn parse_runs<T, E>(b: &[u8], key: &str) -> Option<(T, Vec<Vec<E>>)>
where
    T: DeserializeOwned,
    E: DeserializeOwned + Send,
{
    parse_runs_cut(b, key, CUT_BYTES)
}

fn parse_runs_cut<T, E>(b: &[u8], key: &str, cut_bytes: usize) -> Option<(T, Vec<Vec<E>>)>
where
    T: DeserializeOwned,
    E: DeserializeOwned + Send,
{
    let l = layout(b, key.as_bytes(), cut_bytes)?;
    let mut starts = vec![l.open + 1];
    starts.extend(l.cuts.iter().map(|c| c + 1));
    let mut ends = l.cuts.clone();
    ends.push(l.close);
    let runs: Vec<(usize, usize)> = starts.into_iter().zip(ends).collect();
    let parts: Vec<Vec<E>> = runs
        .par_iter()
        .map(|&(s, e)| {
            // Each worker reuses one buffer: fresh pages for every run cost more than the copy.
            RUN_BUFFER.with_borrow_mut(|buf| {
                buf.clear();
                buf.push(b'[');
                buf.extend_from_slice(&b[s..e]);
                buf.push(b']');
                // Sized from the last run's elements (a tenth more): the runs' vectors do not
                // grow by copies, each worker taking the allocator's lock again and again.
                let capacity = (e - s) / l.element_bytes * 11 / 10 + 1;
                let parsed = parse_vec::<E>(buf, capacity);
                buf.shrink_to(MAX_KEPT_BUFFER);
                parsed
            })
        })
        .collect::<Option<Vec<_>>>()?;
    let mut rest = Vec::with_capacity(b.len() - (l.close - l.open) + 2);
    rest.extend_from_slice(&b[..=l.open]);
    rest.extend_from_slice(&b[l.close..]);
    let value: T = serde_json::from_slice(&rest).ok()?;
    Some((value, parts))
}

/// A JSON array of `E`s, whole, into a vector made with `capacity`.
fn parse_vec<E: DeserializeOwned>(b: &[u8], capacity: usize) -> Option<Vec<E>> {
    use serde::de::{DeserializeSeed, SeqAccess, Visitor};
    struct Sized<E>(usize, std::marker::PhantomData<E>);
    impl<'de, E: serde::Deserialize<'de>> Visitor<'de> for Sized<E> {
        type Value = Vec<E>;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("an array")
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<E>, A::Error> {
            let mut v = Vec::with_capacity(self.0);
            while let Some(e) = seq.next_element()? {
                v.push(e);
            }
            Ok(v)
        }
    }
    impl<'de, E: serde::Deserialize<'de>> DeserializeSeed<'de> for Sized<E> {
        type Value = Vec<E>;
        fn deserialize<D: serde::Deserializer<'de>>(self, d: D) -> Result<Vec<E>, D::Error> {
            d.deserialize_seq(self)
        }
    }
    let mut de = serde_json::Deserializer::from_slice(b);
    let v = Sized(capacity, std::marker::PhantomData)
        .deserialize(&mut de)
        .ok()?;
    de.end().ok()?;
    Some(v)
}

/// The runs as one vector, in order.
pub fn concat<E>(parts: Vec<Vec<E>>) -> Vec<E> {
    let mut all = Vec::with_capacity(parts.iter().map(Vec::len).sum());
    for p in parts {
        all.extend(p);
    }
    all
}

/// Items per chunk of a parallel JSON encoding.
pub const ARRAY_CHUNK: usize = 4096;

/// `items` as the inside of a JSON array, encoded in parallel chunks (rayon: the caller is on
/// the job pool). Joined in order, the chunks are exactly serde_json's encoding of the items.
/// One chunk is encoded where the caller is: a hop to the pool costs more than a few items.
pub fn array_chunks<T: serde::Serialize + Sync>(
    items: &[T],
) -> Result<Vec<bytes::Bytes>, serde_json::Error> {
    let chunk = |i: usize, chunk: &[T]| {
        let mut out = Vec::with_capacity(chunk.len() * 384);
        for (j, item) in chunk.iter().enumerate() {
            if i > 0 || j > 0 {
                out.push(b',');
            }
            serde_json::to_writer(&mut out, item)?;
        }
        Ok(bytes::Bytes::from(out))
    };
    if items.len() <= ARRAY_CHUNK {
        return Ok(vec![chunk(0, items)?]);
    }
    items
        .par_chunks(ARRAY_CHUNK)
        .enumerate()
        .map(|(i, c)| chunk(i, c))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;
    use serde_json::{Value, json};

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Doc {
        #[serde(default)]
        items: Vec<Value>,
        name: Option<String>,
    }

    /// Cut every 300 bytes: many runs from a small body.
    fn split(body: &str) -> Option<Doc> {
        let (mut d, parts) = parse_runs_cut::<Doc, Value>(body.as_bytes(), "items", 300)?;
        d.items = concat(parts);
        Some(d)
    }

    fn serial(body: &str) -> Option<Doc> {
        serde_json::from_str(body).ok()
    }

    #[test]
    fn the_split_parse_is_the_serial_parse() {
        let items: Vec<Value> = (0..500)
            .map(|i| json!({"a": [i, -1.5e3], "s": format!("x],{{\"y\\\"[{i}"), "n": null, "o": {"p": [{"q": i}]}}))
            .collect();
        for body in [
            json!({"name": "n", "items": items}).to_string(),
            json!({"items": items, "name": "}]"}).to_string(),
            serde_json::to_string_pretty(&json!({"items": items})).unwrap(),
            json!({"items": []}).to_string(),
            json!({"items": items[..1]}).to_string(),
        ] {
            let s = serial(&body).unwrap();
            assert_eq!(split(&body).unwrap(), s);
        }
        // The body as it is sent, at the real cut size: several runs.
        let body =
            json!({"items": (0..60_000).map(|i| json!({"v": [i, 0.5]})).collect::<Vec<_>>()})
                .to_string();
        assert!(
            !layout(body.as_bytes(), b"items", CUT_BYTES)
                .unwrap()
                .cuts
                .is_empty()
        );
        let whole = parse_runs(body.as_bytes(), "items").map(|(mut d, runs): (Doc, _)| {
            d.items = concat(runs);
            d
        });
        assert_eq!(whole, serial(&body));
    }

    /// Strings that hold `},{` put cuts in the wrong places: the answer is then the serial
    /// parse's or none, never another value.
    #[test]
    fn a_cut_in_the_wrong_place_never_changes_the_value() {
        let mut wrong = 0;
        for k in 0..40 {
            let items: Vec<Value> = (0..300)
                .map(|i| {
                    let s = "},{".repeat((i * 7 + k) % 5) + &" ".repeat(k);
                    json!({"a": [i], "s": s, "t": format!("}}, {{\"a\":[{i}]}}")})
                })
                .collect();
            let body = json!({"items": items, "name": "m"}).to_string();
            let s = serial(&body).unwrap();
            match split(&body) {
                Some(d) => assert_eq!(d, s),
                None => wrong += 1,
            }
        }
        // Some did cut inside a string (and were refused).
        assert!(wrong > 0);
    }

    #[test]
    fn anything_unusual_goes_to_the_serial_parse() {
        let big: Vec<Value> = (0..403).map(|i| json!({"v": [i]})).collect();
        let ok = json!({"items": big}).to_string();
        assert_eq!(split(&ok).unwrap(), serial(&ok).unwrap());
        for body in [
            // Escaped key, duplicate key, not an array, trailing garbage, broken element,
            // trailing comma, unknown field, not an object, truncated, a last element not an
            // object.
            ok.replacen("\"items\"", "\"it\\u0065ms\"", 1),
            format!("{{\"items\": [], {}", &ok[1..]),
            r#"{"items": 5}"#.to_string(),
            format!("{ok} x"),
            ok.replacen("[1]", "[1,]", 1),
            ok.replacen("}]}", "},]}", 1),
            ok.replacen('{', "{\"z\": 1, ", 1),
            "[1, 2]".to_string(),
            ok[..ok.len() - 3].to_string(),
            ok.replacen("{\"v\":[402]}", "[402]", 1),
        ] {
            assert_eq!(split(&body), None, "{}", &body[..body.len().min(80)]);
        }
        // An element that is not an object inside a run is serde_json's to take: the value is
        // the serial one.
        let inner = ok.replacen("{\"v\":[1]}", "[1]", 1);
        assert_eq!(split(&inner).unwrap(), serial(&inner).unwrap());
        // The escaped key is still the field for serde_json, serially.
        let escaped = ok.replacen("\"items\"", "\"it\\u0065ms\"", 1);
        assert_eq!(serial(&escaped).unwrap().items.len(), 403);
    }
}
