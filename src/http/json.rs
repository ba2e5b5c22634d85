//! A large JSON body whose bulk is one array (a localize job's `samples`) is parsed on every
//! core: a scan of the JSON structure finds the array and cuts it into runs of whole elements,
//! serde_json parses each run on its own, and the rest of the object is parsed with an empty
//! array in the array's place. The scan tracks strings and nesting exactly, so for valid JSON the
//! runs are the array's elements (and whatever the cuts, a value is only accepted when every
//! run and the rest parse, which makes the whole body valid JSON with that value); for anything else (the key spelled with escapes, a duplicate
//! key, a run or the rest that does not parse) the answer is `None` and the caller parses the body
//! serially, which also gives the error its pointer. Accepting here therefore means serde_json
//! accepts the same body serially, with the same value.

use rayon::prelude::*;
use serde::de::DeserializeOwned;

/// Elements per run parsed by one task.
const RUN: usize = 2048;
/// A worker's run buffer is kept up to this size between bodies.
const MAX_KEPT_BUFFER: usize = 4 << 20;

thread_local! {
    static RUN_BUFFER: std::cell::RefCell<Vec<u8>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Where the array under the top-level `key` is: `open` is its `[`, `close` its `]`, and
/// `cuts[i]` the index of the comma that ends run `i` (every `RUN`-th element).
#[derive(Debug, PartialEq)]
struct Layout {
    open: usize,
    close: usize,
    cuts: Vec<usize>,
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

/// The array at `b[open]` (a `[`) of objects: its closing bracket and the run cuts. An
/// element that is not an object gives `None` (the serial parse will say what is wrong).
fn scan_array(b: &[u8], open: usize) -> Option<(usize, Vec<usize>)> {
    let mut cuts = Vec::new();
    let mut i = skip_ws(b, open + 1);
    if b.get(i) == Some(&b']') {
        return Some((i, cuts));
    }
    let mut elements = 0usize;
    loop {
        if b.get(i) != Some(&b'{') {
            return None;
        }
        i = skip_ws(b, skip_object(b, i)?);
        elements += 1;
        match b.get(i)? {
            b',' => {
                if elements.is_multiple_of(RUN) {
                    cuts.push(i);
                }
                i = skip_ws(b, i + 1);
            }
            b']' => return Some((i, cuts)),
            _ => return None,
        }
    }
}

/// Find the array under the top-level `key` of the object `b`.
fn layout(b: &[u8], key: &[u8]) -> Option<Layout> {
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
            let (close, cuts) = scan_array(b, i)?;
            found = Some(Layout {
                open: i,
                close,
                cuts,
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
    let l = layout(b, key.as_bytes())?;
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
                let parsed = serde_json::from_slice::<Vec<E>>(buf).ok();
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

/// The runs as one vector, in order.
pub fn concat<E>(parts: Vec<Vec<E>>) -> Vec<E> {
    let mut all = Vec::with_capacity(parts.iter().map(Vec::len).sum());
    for p in parts {
        all.extend(p);
    }
    all
}

/// [`parse_runs`], the elements set into the value by `put`.
pub fn parse_split<T, E>(b: &[u8], key: &str, put: impl FnOnce(&mut T, Vec<E>)) -> Option<T>
where
    T: DeserializeOwned,
    E: DeserializeOwned + Send,
{
    let (mut value, parts) = parse_runs(b, key)?;
    put(&mut value, concat(parts));
    Some(value)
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

    fn split(body: &str) -> Option<Doc> {
        parse_split(body.as_bytes(), "items", |d: &mut Doc, v| d.items = v)
    }

    fn serial(body: &str) -> Option<Doc> {
        serde_json::from_str(body).ok()
    }

    #[test]
    fn the_split_parse_is_the_serial_parse() {
        let items: Vec<Value> = (0..3 * RUN + 17)
            .map(|i| json!({"a": [i, -1.5e3], "s": format!("x],{{\"y\\\"[{i}"), "n": null}))
            .collect();
        for body in [
            json!({"name": "n", "items": items}).to_string(),
            json!({"items": items, "name": "}]"}).to_string(),
            serde_json::to_string_pretty(&json!({"items": items})).unwrap(),
            json!({"items": []}).to_string(),
        ] {
            let s = serial(&body).unwrap();
            assert_eq!(split(&body).unwrap(), s);
        }
    }

    #[test]
    fn anything_unusual_goes_to_the_serial_parse() {
        let big: Vec<Value> = (0..RUN + 3).map(|i| json!({"v": [i]})).collect();
        let ok = json!({"items": big}).to_string();
        assert_eq!(split(&ok).unwrap(), serial(&ok).unwrap());
        for body in [
            // Escaped key, duplicate key, not an array, trailing garbage, broken element,
            // trailing comma, unknown field, not an object, truncated, an element not an object.
            ok.replacen("\"items\"", "\"it\\u0065ms\"", 1),
            format!("{{\"items\": [], {}", &ok[1..]),
            r#"{"items": 5}"#.to_string(),
            format!("{ok} x"),
            ok.replacen("[1]", "[1,]", 1),
            ok.replacen("}]}", "},]}", 1),
            ok.replacen('{', "{\"z\": 1, ", 1),
            "[1, 2]".to_string(),
            ok[..ok.len() - 3].to_string(),
            ok.replacen("{\"v\":[1]}", "[1]", 1),
        ] {
            assert_eq!(split(&body), None, "{}", &body[..body.len().min(80)]);
        }
        // The escaped key is still the field for serde_json, serially.
        let escaped = ok.replacen("\"items\"", "\"it\\u0065ms\"", 1);
        assert_eq!(serial(&escaped).unwrap().items.len(), RUN + 3);
    }
}
