//! Geosoft XYZ (ASCII), the format field software writes: the samples the CSV holds, read row
//! by row with the line of the file each came from.
//!
//! - Lines beginning with `/` are comments; the last one before the first sample that has as
//!   many names as that sample has values (the last one, when none has) names the columns,
//!   with the CSV's names (`/ x_m y_m z_m heading_deg s1_x_nt … s4_z_nt time_s`).
//! - `Line N` and `Tie N` rows begin a survey line: without a `line` column, every sample below
//!   one is on line N (a tie line on line −N, so that ties and lines are numbered apart).
//! - Values are separated by spaces, tabs or commas; `*` is Geosoft's dummy (no value), and a
//!   sample needs every value its columns name: it is refused with its line.

use std::io::BufRead;

use super::Failure;

/// XYZ rows as CSV records: the header (with `line` appended when the file has none and its
/// `Line` rows give it) and each sample's fields.
pub(super) struct XyzRows {
    input: String,
    lines: Box<dyn BufRead>,
    /// The line of the file last read (1-based).
    at: u64,
    /// The survey line of the `Line`/`Tie` row above, when the header has no `line` column.
    line: Option<i64>,
    /// The file has no `line` column: it is made from the `Line` and `Tie` rows.
    made_line: bool,
    /// The first sample, read while looking for the header.
    first: Option<(csv::StringRecord, u64)>,
    text: String,
}

/// A `Line N` or `Tie N` row's survey line, or `None` for another row.
fn line_row(fields: &[&str]) -> Option<Result<i64, String>> {
    let [kind, n] = fields else {
        return None;
    };
    let tie = kind.eq_ignore_ascii_case("tie");
    if !(tie || kind.eq_ignore_ascii_case("line")) {
        return None;
    }
    Some(match n.parse::<i64>() {
        Ok(0) if tie => Err("Tie 0: a tie line is numbered −N, and −0 is line 0".to_string()),
        Ok(n) if tie => Ok(-n),
        Ok(n) => Ok(n),
        Err(_) => Err(format!(
            "{kind} {n}: a line's number must be a whole number"
        )),
    })
}

fn split(text: &str) -> Vec<&str> {
    text.split(|c: char| c.is_whitespace() || c == ',')
        .filter(|f| !f.is_empty())
        .collect()
}

impl XyzRows {
    /// The rows after the file's header, the header (the names of the last comment before its
    /// first sample) and its line.
    pub(super) fn open(
        input: &str,
        lines: Box<dyn BufRead>,
    ) -> Result<(Self, Vec<String>, u64), Failure> {
        let mut rows = Self {
            input: input.to_string(),
            lines,
            at: 0,
            line: None,
            made_line: false,
            first: None,
            text: String::new(),
        };
        let mut comments: Vec<(Vec<String>, u64)> = Vec::new();
        let mut line = None;
        loop {
            if !rows.read_line()? {
                return Err(Failure::refused(format!("{input}: no samples")));
            }
            let owned = std::mem::take(&mut rows.text);
            let text = owned.trim();
            if let Some(comment) = text.strip_prefix('/') {
                let names = split(comment);
                if !names.is_empty() {
                    comments.push((names.iter().map(|s| s.to_string()).collect(), rows.at));
                }
                continue;
            }
            let fields = split(text);
            if fields.is_empty() {
                continue;
            }
            if let Some(n) = line_row(&fields) {
                line = Some(n.map_err(|e| rows.refused(e))?);
                continue;
            }
            let named = comments
                .iter()
                .rposition(|(names, _)| names.len() == fields.len())
                .or(comments.len().checked_sub(1));
            let (mut header, header_line) =
                named.map(|i| comments.swap_remove(i)).ok_or_else(|| {
                    rows.refused(
                        "a sample before any comment line naming the columns (`/ x_m y_m z_m …`, \
                     the CSV's names)"
                            .to_string(),
                    )
                })?;
            rows.made_line = !header.iter().any(|h| h == "line");
            if rows.made_line {
                header.push("line".to_string());
                // `line` goes before `time_s`, as the CSV has them.
                if let Some(t) = header.iter().position(|h| h == "time_s") {
                    let l = header.pop().unwrap_or_default();
                    header.insert(t, l);
                }
            }
            rows.line = line;
            let record = rows.record(&fields, &header)?;
            rows.first = Some((record, rows.at));
            return Ok((rows, header, header_line));
        }
    }

    fn read_line(&mut self) -> Result<bool, Failure> {
        self.text.clear();
        let n = self
            .lines
            .read_line(&mut self.text)
            .map_err(|e| Failure::io(&self.input, e))?;
        self.at += 1;
        Ok(n > 0)
    }

    fn refused(&self, why: String) -> Failure {
        Failure::refused(format!("{}: line {}: {why}", self.input, self.at))
    }

    /// A sample row's fields as a record of `header`'s columns, the line made from the `Line`
    /// rows put where the header has it.
    fn record(&self, fields: &[&str], header: &[String]) -> Result<csv::StringRecord, Failure> {
        if let Some(c) = fields.iter().position(|f| *f == "*") {
            let name = header
                .iter()
                .filter(|h| !(self.made_line && *h == "line"))
                .nth(c)
                .map_or("?", String::as_str);
            return Err(self.refused(format!(
                "column {} ({name}) is * (Geosoft's dummy: no value); a sample needs every \
                 value its columns name",
                c + 1
            )));
        }
        let mut record = csv::StringRecord::new();
        let mut given = fields.iter();
        for h in header {
            if self.made_line && h == "line" {
                let line = self.line.ok_or_else(|| {
                    self.refused(
                        "a sample before any `Line N` row, in a file with no line column"
                            .to_string(),
                    )
                })?;
                record.push_field(&line.to_string());
            } else {
                // A short row keeps its length, and is refused by the reader naming it.
                match given.next() {
                    Some(f) => record.push_field(f),
                    None => break,
                }
            }
        }
        for f in given {
            record.push_field(f);
        }
        Ok(record)
    }

    /// The next sample into `record` and its line in the file; `None` at the end.
    pub(super) fn next(
        &mut self,
        header: &[String],
        record: &mut csv::StringRecord,
    ) -> Result<Option<u64>, Failure> {
        if let Some((first, at)) = self.first.take() {
            *record = first;
            return Ok(Some(at));
        }
        loop {
            if !self.read_line()? {
                return Ok(None);
            }
            let text = self.text.trim();
            if text.starts_with('/') {
                continue;
            }
            let fields = split(text);
            if fields.is_empty() {
                continue;
            }
            if let Some(n) = line_row(&fields) {
                let n = n.map_err(|e| self.refused(e))?;
                self.line = Some(n);
                continue;
            }
            *record = self.record(&fields, header)?;
            return Ok(Some(self.at));
        }
    }
}
