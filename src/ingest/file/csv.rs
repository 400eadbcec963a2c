//! Delimited-text recordings (CSV and the like), read with the `csv` crate and written by
//! hand.
//!
//! Role: read one-column-per-channel text files into a [`Recording`], and write them.
//!
//! * Separators: comma, semicolon, tab or runs of whitespace, detected from the first
//!   line (a semicolon or tab file may use a decimal comma). Cells may be quoted as RFC 4180
//!   says, a quoted cell holding the separator. Blank lines and lines starting with `#` are
//!   skipped.
//! * The file is read as a stream: memory holds the columns, one line and a buffer, never
//!   the whole text; every line's length and the file's size are bounded by
//!   [`ReadLimits`](super::ReadLimits).
//! * A first row that does not parse as numbers is a header giving the channel names;
//!   otherwise channels are `ch0`, `ch1`…
//! * A first column named `time_s` or `time` is a time axis: the sample rate is derived
//!   from it, and it is not a channel. [`write()`] writes such files.
//! * **FEMTO PRONOSTIA** files (six numeric columns, no header: hour, minute, second,
//!   microsecond, horizontal and vertical acceleration) are recognised by their clock
//!   columns: channels `horiz` and `vert`, sample rate from the time columns.
//!
//! Derived sample rates are the inverse of the mean of the regular time steps (those
//! within ±50 % of the median step), rounded to the precision the time stamps carry: the
//! FEMTO microsecond column is often written with five significant digits, so single steps
//! are 30 or 40 µs, but the mean over a record gives 25 600 Hz.

use super::wav::{WriteError, WriteErrorKind};
use super::{Channel, Format, ReadError, ReadErrorKind, Recording, Sourced};
use std::io::{BufRead, Read, Write};
use std::path::Path;

/// How the cells of a line are separated.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sep {
    Byte(u8),
    Whitespace,
}

impl Sep {
    /// Semicolon, then tab, then comma, else whitespace, outside quoted cells: a semicolon
    /// or tab file may use commas as decimal marks.
    fn detect(line: &str) -> Sep {
        let mut quoted = false;
        let line: String = line
            .chars()
            .filter(|&c| {
                if c == '"' {
                    quoted = !quoted;
                }
                !quoted && c != '"'
            })
            .collect();
        if line.contains(';') {
            Sep::Byte(b';')
        } else if line.contains('\t') {
            Sep::Byte(b'\t')
        } else if line.contains(',') {
            Sep::Byte(b',')
        } else {
            Sep::Whitespace
        }
    }

    fn decimal_comma(self) -> bool {
        matches!(self, Sep::Byte(b';') | Sep::Byte(b'\t'))
    }
}

/// Strips one pair of matching surrounding quotes.
fn unquote(s: &str) -> &str {
    for q in ['"', '\''] {
        if s.len() >= 2
            && let Some(inner) = s.strip_prefix(q).and_then(|t| t.strip_suffix(q))
        {
            return inner.trim();
        }
    }
    s
}

/// A cell as a number (`1.9691e+05`, `-0.146`, with a decimal comma when allowed).
fn parse_num(cell: &str, decimal_comma: bool) -> Option<f64> {
    if let Ok(x) = cell.parse::<f64>() {
        return Some(x);
    }
    if decimal_comma && cell.contains(',') {
        return cell.replace(',', ".").parse().ok();
    }
    None
}

/// A cell for a message: quoted, cut to 40 characters.
fn show(cell: &str) -> String {
    if cell.is_empty() {
        "an empty cell".into()
    } else if cell.chars().count() > 40 {
        let cut: String = cell.chars().take(40).collect();
        format!("{cut:?}…")
    } else {
        format!("{cell:?}")
    }
}

/// Reads a delimited-text recording (see the module documentation for the layouts).
///
/// # Errors
/// [`ReadError`] naming the file: unreadable, not UTF-8, a non-numeric cell or a row of a
/// different length (naming the line and column), or no data rows.
pub fn read(path: &Path) -> Result<Recording, ReadError> {
    read_within(path, &super::ReadLimits::from_env())
}

/// Most columns of a table: far more channels than any recorder has, and a bound on the
/// per-column vectors a garbled line could make.
pub const MAX_COLUMNS: usize = 4096;

/// [`read`] within `limits`: the file's size and every line's length.
///
/// # Errors
/// As [`read`], and [`ReadErrorKind::TooLarge`] for a file, a line or a row beyond the
/// limits.
pub fn read_within(path: &Path, limits: &super::ReadLimits) -> Result<Recording, ReadError> {
    let err = |kind| ReadError::new(path, kind);
    let file = std::fs::File::open(path).map_err(|e| err(e.into()))?;
    let len = file.metadata().map_err(|e| err(e.into()))?.len();
    if len > limits.max_bytes as u64 {
        return Err(err(ReadErrorKind::TooLarge(format!(
            "the file is {len} bytes, more than the limit of {} ({} sets it in MiB)",
            limits.max_bytes,
            super::MAX_MB_ENV
        ))));
    }
    let table = read_table(Bounded::new(file, limits)).map_err(err)?;
    build(path, table).map_err(err)
}

/// A limit of [`Bounded`] that the input went beyond, carried through the readers above
/// it as the source of an I/O error.
#[derive(Debug)]
struct LimitExceeded(String);

impl std::fmt::Display for LimitExceeded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for LimitExceeded {}

/// A reader that fails once the input passes the file limit or a line passes the line
/// limit, before any parser above it has buffered the line: a line of millions of cells
/// never becomes millions of cells. An overlong line is counted to its end (without being
/// kept) so that the error says how long it is.
struct Bounded<R> {
    inner: R,
    max_bytes: usize,
    max_line_bytes: usize,
    total: usize,
    /// The current line, 1-based, and its bytes so far.
    line_no: usize,
    line_len: usize,
    failed: Option<String>,
}

impl<R: Read> Bounded<R> {
    fn new(inner: R, limits: &super::ReadLimits) -> Bounded<R> {
        Bounded {
            inner,
            max_bytes: limits.max_bytes,
            max_line_bytes: limits.max_line_bytes,
            total: 0,
            line_no: 1,
            line_len: 0,
            failed: None,
        }
    }

    fn fail(&mut self, message: String) -> std::io::Error {
        self.failed = Some(message.clone());
        std::io::Error::other(LimitExceeded(message))
    }

    /// The bytes of an overlong line still unread, up to its end or the file limit.
    fn rest_of_line(&mut self) -> std::io::Result<usize> {
        let mut len = 0;
        let mut chunk = vec![0u8; 1 << 16];
        loop {
            let n = self.inner.read(&mut chunk)?;
            self.total += n;
            if n == 0 || self.total > self.max_bytes {
                return Ok(len);
            }
            match chunk[..n].iter().position(|&b| b == b'\n') {
                Some(end) => return Ok(len + end),
                None => len += n,
            }
        }
    }
}

impl<R: Read> Read for Bounded<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if let Some(m) = &self.failed {
            return Err(std::io::Error::other(LimitExceeded(m.clone())));
        }
        let n = self.inner.read(buf)?;
        self.total += n;
        if self.total > self.max_bytes {
            let m = format!(
                "the file grew beyond the limit of {} bytes while read",
                self.max_bytes
            );
            return Err(self.fail(m));
        }
        let mut rest = &buf[..n];
        while !rest.is_empty() {
            let (piece, newline) = match rest.iter().position(|&b| b == b'\n') {
                Some(i) => (&rest[..i], true),
                None => (rest, false),
            };
            if self.line_len + piece.len() > self.max_line_bytes {
                let more = if newline { 0 } else { self.rest_of_line()? };
                let m = format!(
                    "line {} is {} bytes long, more than the limit of {} bytes per line",
                    self.line_no,
                    self.line_len + piece.len() + more,
                    self.max_line_bytes
                );
                return Err(self.fail(m));
            }
            if newline {
                self.line_no += 1;
                self.line_len = 0;
                rest = &rest[piece.len() + 1..];
            } else {
                self.line_len += piece.len();
                rest = &[];
            }
        }
        Ok(n)
    }
}

/// The error of a failed read: the limit passed, or the I/O error.
fn io_kind(e: std::io::Error) -> ReadErrorKind {
    if let Some(LimitExceeded(m)) = e.get_ref().and_then(|s| s.downcast_ref::<LimitExceeded>()) {
        return ReadErrorKind::TooLarge(m.clone());
    }
    if e.kind() == std::io::ErrorKind::InvalidData {
        return ReadErrorKind::Corrupt("not UTF-8 text".into());
    }
    ReadErrorKind::Io(e)
}

/// The table in a text file.
struct Table {
    /// Header names, when the first row is a header.
    header: Option<Vec<String>>,
    /// Values, one vector per column.
    columns: Vec<Vec<f64>>,
}

/// A line to skip: blank, or a comment.
fn skipped(line: &str) -> bool {
    let t = line.trim();
    t.is_empty() || t.starts_with('#')
}

/// The table being filled row by row.
struct TableBuilder {
    first_no: usize,
    decimal_comma: bool,
    header: Option<Vec<String>>,
    columns: Vec<Vec<f64>>,
}

impl TableBuilder {
    /// A table whose first row, on line `first_no`, holds `cells`: a header when they do
    /// not all read as numbers.
    fn start(first_no: usize, cells: &[&str], decimal_comma: bool) -> Result<Self, ReadErrorKind> {
        let ncols = cells.len();
        if ncols > MAX_COLUMNS {
            return Err(ReadErrorKind::TooLarge(format!(
                "line {first_no} has {ncols} columns, more than the {MAX_COLUMNS} a table may have"
            )));
        }
        let mut t = TableBuilder {
            first_no,
            decimal_comma,
            header: None,
            columns: vec![Vec::new(); ncols],
        };
        if cells.iter().all(|c| parse_num(c, decimal_comma).is_some()) {
            t.row(first_no, cells)?;
        } else {
            t.header = Some(
                cells
                    .iter()
                    .enumerate()
                    .map(|(i, c)| {
                        if c.is_empty() {
                            format!("ch{i}")
                        } else {
                            (*c).to_string()
                        }
                    })
                    .collect(),
            );
        }
        Ok(t)
    }

    /// Adds the row of line `no`.
    fn row(&mut self, no: usize, cells: &[&str]) -> Result<(), ReadErrorKind> {
        let ncols = self.columns.len();
        if cells.len() != ncols {
            let n = cells.len();
            return Err(ReadErrorKind::Corrupt(format!(
                "line {no} has {n} column{}, but line {} has {ncols}",
                if n == 1 { "" } else { "s" },
                self.first_no
            )));
        }
        for (j, (col, c)) in self.columns.iter_mut().zip(cells).enumerate() {
            let Some(x) = parse_num(c, self.decimal_comma) else {
                return Err(ReadErrorKind::Corrupt(format!(
                    "line {no}, column {}: {} is not a number",
                    j + 1,
                    show(c)
                )));
            };
            col.push(x);
        }
        Ok(())
    }

    fn finish(self) -> Result<Table, ReadErrorKind> {
        if self.columns.first().is_none_or(Vec::is_empty) {
            return Err(ReadErrorKind::NoSignal(
                "the file holds a header row but no data rows".into(),
            ));
        }
        Ok(Table {
            header: self.header,
            columns: self.columns,
        })
    }
}

/// The cells of a record, trimmed and unquoted; a separator ending the line does not
/// start an extra cell.
fn cells_of<'a>(fields: impl Iterator<Item = &'a str>, out: &mut Vec<&'a str>) {
    out.clear();
    out.extend(fields.map(|f| unquote(f.trim())));
    if out.len() > 1 && out.last().is_some_and(|c| c.is_empty()) {
        out.pop();
    }
}

/// Reads the header and numeric columns from `input`: the first data line by hand (for
/// the separator), then whitespace-separated lines by hand or delimited records with the
/// `csv` crate.
fn read_table(input: impl Read) -> Result<Table, ReadErrorKind> {
    let mut input = std::io::BufReader::new(input);
    let mut first = String::new();
    let mut first_no = 0usize;
    loop {
        first.clear();
        if input.read_line(&mut first).map_err(io_kind)? == 0 {
            return Err(ReadErrorKind::NoSignal(
                "the file holds no data rows".into(),
            ));
        }
        first_no += 1;
        if first_no == 1 && first.starts_with('\u{feff}') {
            first.drain(..'\u{feff}'.len_utf8());
        }
        if !skipped(&first) {
            break;
        }
    }
    // A quoted cell of the first row may hold line breaks: the row ends where its quotes
    // are balanced.
    let start_no = first_no;
    while first.matches('"').count() % 2 == 1 {
        if input.read_line(&mut first).map_err(io_kind)? == 0 {
            break;
        }
        first_no += 1;
    }
    let sep = Sep::detect(&first);
    let dc = sep.decimal_comma();
    match sep {
        Sep::Whitespace => {
            let mut cells = Vec::new();
            cells_of(first.split_whitespace(), &mut cells);
            let mut table = TableBuilder::start(start_no, &cells, dc)?;
            let mut line = String::new();
            let mut no = first_no;
            loop {
                line.clear();
                if input.read_line(&mut line).map_err(io_kind)? == 0 {
                    break;
                }
                no += 1;
                if skipped(&line) {
                    continue;
                }
                let mut cells = Vec::new();
                cells_of(line.split_whitespace(), &mut cells);
                table.row(no, &cells)?;
            }
            table.finish()
        }
        Sep::Byte(b) => {
            // The parser skips blank and comment lines without counting them, and a
            // record's start offset lies before the blank lines it skipped: the lines are
            // counted here, from the offset where each record ends (a row spanning lines
            // in a quoted cell is named by its last line).
            let newlines = LineStarts::default();
            let mut reader = ::csv::ReaderBuilder::new()
                .delimiter(b)
                .has_headers(false)
                .flexible(true)
                .comment(Some(b'#'))
                .from_reader(LineCounter {
                    inner: std::io::Cursor::new(first.into_bytes()).chain(input),
                    read: 0,
                    newlines: newlines.clone(),
                });
            let mut lines = LineNumbers {
                newlines,
                line: start_no,
            };
            let mut record = ::csv::StringRecord::new();
            let mut table: Option<TableBuilder> = None;
            loop {
                match reader.read_record(&mut record) {
                    Ok(true) => {}
                    Ok(false) => break,
                    Err(e) => {
                        return Err(match e.into_kind() {
                            ::csv::ErrorKind::Io(e) => io_kind(e),
                            ::csv::ErrorKind::Utf8 { pos, .. } => ReadErrorKind::Corrupt(format!(
                                "line {} is not UTF-8 text",
                                pos.map_or(lines.line, |p| lines.at(p.byte()))
                            )),
                            other => ReadErrorKind::Corrupt(format!("{other:?}")),
                        });
                    }
                }
                let no = lines.at(reader.position().byte().saturating_sub(1));
                let lead = record.get(0).unwrap_or("").trim();
                if (record.len() <= 1 && lead.is_empty()) || lead.starts_with('#') {
                    continue;
                }
                let mut cells = Vec::with_capacity(record.len());
                cells_of(record.iter(), &mut cells);
                match &mut table {
                    None => table = Some(TableBuilder::start(no, &cells, dc)?),
                    Some(t) => t.row(no, &cells)?,
                }
            }
            match table {
                Some(t) => t.finish(),
                None => Err(ReadErrorKind::NoSignal(
                    "the file holds no data rows".into(),
                )),
            }
        }
    }
}

/// The byte offsets of the line breaks read ahead of the parser's last record.
type LineStarts = std::rc::Rc<std::cell::RefCell<std::collections::VecDeque<u64>>>;

/// A reader that notes where its line breaks are, for [`LineNumbers`]. Only the breaks
/// not yet passed by a record are kept: those in the parser's read-ahead buffer and in
/// the record it is reading.
struct LineCounter<R> {
    inner: R,
    read: u64,
    newlines: LineStarts,
}

impl<R: Read> Read for LineCounter<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        let mut q = self.newlines.borrow_mut();
        for (i, _) in buf[..n].iter().enumerate().filter(|(_, b)| **b == b'\n') {
            q.push_back(self.read + i as u64);
        }
        self.read += n as u64;
        Ok(n)
    }
}

/// Line numbers of byte offsets, asked in increasing order.
struct LineNumbers {
    newlines: LineStarts,
    /// The line of the last offset asked.
    line: usize,
}

impl LineNumbers {
    /// The line holding byte `offset`.
    fn at(&mut self, offset: u64) -> usize {
        let mut q = self.newlines.borrow_mut();
        while q.front().is_some_and(|&nl| nl < offset) {
            q.pop_front();
            self.line += 1;
        }
        self.line
    }
}

/// True when the six columns look like FEMTO PRONOSTIA: hour, minute, second integers on
/// a clock, microsecond in [0, 10⁶), then two accelerations.
fn is_femto(t: &Table) -> bool {
    let clock = |col: &[f64], max: f64| {
        col.iter()
            .all(|&x| x.fract() == 0.0 && (0.0..max).contains(&x))
    };
    t.header.is_none()
        && t.columns.len() == 6
        && clock(&t.columns[0], 24.0)
        && clock(&t.columns[1], 60.0)
        && clock(&t.columns[2], 61.0)
        && t.columns[3].iter().all(|&x| (0.0..1e6).contains(&x))
}

/// Sample rate from time stamps in seconds: the inverse of the mean of the regular steps
/// (within ±50 % of the median step), rounded to the precision the stamps support. `None`
/// when the time does not advance.
fn rate_from_times(t: &[f64]) -> Option<f64> {
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    if steps.is_empty() || steps.iter().any(|d| !d.is_finite()) {
        return None;
    }
    let mid = steps.len() / 2;
    let median = *steps.select_nth_unstable_by(mid, f64::total_cmp).1;
    if median <= 0.0 {
        return None;
    }
    let (mut sum, mut count, mut lo, mut hi) = (0.0, 0usize, f64::INFINITY, f64::NEG_INFINITY);
    for &d in steps
        .iter()
        .filter(|&&d| d >= 0.5 * median && d <= 1.5 * median)
    {
        sum += d;
        count += 1;
        lo = lo.min(d);
        hi = hi.max(d);
    }
    let mean = sum / count as f64;
    let rate = 1.0 / mean;
    // The stamps' quantisation shows as the spread of single steps; over `count` steps it
    // leaves an uncertainty of about spread / count on the mean step.
    let rel = ((hi - lo) / (count as f64 * mean)).clamp(1e-9, 1e-3);
    Some(round_within(rate, rate * rel))
}

/// The value with the fewest significant digits within `tol` of `x` (`x` > 0).
fn round_within(x: f64, tol: f64) -> f64 {
    let top = x.log10().floor() as i32;
    for digits in 1..=17 {
        let e = top - digits + 1;
        let v = if e >= 0 {
            let s = 10f64.powi(e);
            (x / s).round() * s
        } else {
            let s = 10f64.powi(-e);
            (x * s).round() / s
        };
        if (v - x).abs() <= tol {
            return v;
        }
    }
    x
}

fn to_f32(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// Builds the recording from text read from `path`.
#[cfg(test)]
fn parse(path: &Path, text: &str) -> Result<Recording, ReadErrorKind> {
    build(path, read_table(text.as_bytes())?)
}

/// The recording that `table`, read from `path`, holds.
fn build(path: &Path, table: Table) -> Result<Recording, ReadErrorKind> {
    let make = |channels, sample_rate_hz| Recording {
        path: path.to_path_buf(),
        format: Format::Csv,
        channels,
        sample_rate_hz,
        shaft_speed_rpm: None,
    };
    if is_femto(&table) {
        let c = &table.columns;
        let times: Vec<f64> = (0..c[0].len())
            .map(|i| c[0][i] * 3600.0 + c[1][i] * 60.0 + c[2][i] + c[3][i] * 1e-6)
            .collect();
        let rate = rate_from_times(&times)
            .map(|r| Sourced::new(r, "time columns (mean of steps near the median)"));
        let channels = vec![
            Channel {
                name: "horiz".into(),
                source: "column 5".into(),
                samples: to_f32(&c[4]),
            },
            Channel {
                name: "vert".into(),
                source: "column 6".into(),
                samples: to_f32(&c[5]),
            },
        ];
        return Ok(make(channels, rate));
    }
    let names: Vec<String> = match &table.header {
        Some(h) => h.clone(),
        None => (0..table.columns.len()).map(|i| format!("ch{i}")).collect(),
    };
    let time_axis = names.first().is_some_and(|n| {
        table.header.is_some()
            && (n.eq_ignore_ascii_case("time_s") || n.eq_ignore_ascii_case("time"))
    });
    let (rate, skip) = if time_axis {
        let r = rate_from_times(&table.columns[0]).map(|r| {
            Sourced::new(
                r,
                format!("column {} (mean of steps near the median)", names[0]),
            )
        });
        (r, 1)
    } else {
        (None, 0)
    };
    let channels: Vec<Channel> = table
        .columns
        .iter()
        .zip(&names)
        .enumerate()
        .skip(skip)
        .map(|(j, (col, name))| Channel {
            name: name.clone(),
            source: format!("column {}", j + 1),
            samples: to_f32(col),
        })
        .collect();
    if channels.is_empty() {
        return Err(ReadErrorKind::NoSignal(
            "the only column is the time axis".into(),
        ));
    }
    Ok(make(channels, rate))
}

/// Writes a comma-separated file: a header row `time_s,<names…>`, then one row per
/// sample with the time in seconds (`i / sample_rate_hz`) and each channel's value, in
/// the shortest form that reads back exactly. [`read`] recognises the time column.
///
/// # Errors
/// [`WriteErrorKind::InvalidInput`] for no channels, a name count different from the
/// channel count, channels of unequal length, a non-positive or non-finite sample rate, or
/// a name that is empty or holds a comma, quote, `#` or line break;
/// [`WriteErrorKind::Io`] when the file cannot be written.
pub fn write(
    path: &Path,
    sample_rate_hz: f64,
    names: &[&str],
    channels: &[&[f32]],
) -> Result<(), WriteError> {
    let invalid = |m: String| WriteError::new(path, WriteErrorKind::InvalidInput(m));
    let Some(first) = channels.first() else {
        return Err(invalid("no channels to write".into()));
    };
    if names.len() != channels.len() {
        return Err(invalid(format!(
            "{} names for {} channels",
            names.len(),
            channels.len()
        )));
    }
    if !(sample_rate_hz.is_finite() && sample_rate_hz > 0.0) {
        return Err(invalid(format!("sample rate {sample_rate_hz} Hz")));
    }
    let len = first.len();
    if let Some((i, c)) = channels.iter().enumerate().find(|(_, c)| c.len() != len) {
        return Err(invalid(format!(
            "channels of unequal length: {} has {len} samples, {} has {}",
            names[0],
            names[i],
            c.len()
        )));
    }
    if let Some(bad) = names.iter().find(|n| {
        n.trim().is_empty() || n.trim() != **n || n.contains([',', '"', '\'', '#', '\n', '\r'])
    }) {
        return Err(invalid(format!(
            "channel name {bad:?} is empty, padded, or holds a comma, quote, '#' or line break"
        )));
    }
    let io = |e: std::io::Error| WriteError::new(path, WriteErrorKind::Io(e));
    let file = std::fs::File::create(path).map_err(io)?;
    let mut w = std::io::BufWriter::new(file);
    let mut line = String::from("time_s");
    for n in names {
        line.push(',');
        line.push_str(n);
    }
    line.push('\n');
    w.write_all(line.as_bytes()).map_err(io)?;
    for i in 0..len {
        line.clear();
        use std::fmt::Write as _;
        let _ = write!(line, "{}", i as f64 / sample_rate_hz);
        for c in channels {
            let _ = write!(line, ",{}", c[i]);
        }
        line.push('\n');
        w.write_all(line.as_bytes()).map_err(io)?;
    }
    w.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_ok(text: &str) -> Recording {
        parse(Path::new("t.csv"), text).unwrap_or_else(|e| panic!("{e}"))
    }

    fn parse_err(text: &str) -> String {
        match parse(Path::new("t.csv"), text) {
            Ok(_) => panic!("parsed: {text:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn separators_headers_and_decimal_commas() {
        let r = parse_ok("\"DE\",\"FE\"\r\n1,2\r\n3,4\r\n");
        assert_eq!(r.channel_names(), ["DE", "FE"]);
        assert_eq!(r.channels[1].samples, [2.0, 4.0]);
        assert_eq!(r.channels[1].source, "column 2");
        assert!(r.sample_rate_hz.is_none());
        let r = parse_ok("a;b\n1,5;-2,25\n3;4\n");
        assert_eq!(r.channels[0].samples, [1.5, 3.0]);
        assert_eq!(r.channels[1].samples, [-2.25, 4.0]);
        let r = parse_ok("1\t2\t3\n4\t5\t6\n");
        assert_eq!(r.channel_names(), ["ch0", "ch1", "ch2"]);
        let r = parse_ok("# comment\n\n  1.5e-3   2 \n 3  4\n");
        assert_eq!(r.channels[0].samples, [1.5e-3, 3.0]);
        let r = parse_ok("1,2,\n3,4,\n");
        assert_eq!(r.channels.len(), 2);
        let r = parse_ok("\u{feff}x\n1\n2\n");
        assert_eq!(r.channel_names(), ["x"]);
    }

    #[test]
    fn a_quoted_cell_may_hold_the_separator() {
        let r = parse_ok("\"acc, x\",\"b;c\",d\n1,2,3\n\"4\",5,6\n");
        assert_eq!(r.channel_names(), ["acc, x", "b;c", "d"]);
        assert_eq!(r.channels[0].samples, [1.0, 4.0]);
        let r = parse_ok("\"a;b\";c\n1,5;2\n");
        assert_eq!(r.channel_names(), ["a;b", "c"]);
        assert_eq!(r.channels[0].samples, [1.5]);
        // A quoted line break stays inside its cell, and the lines are still counted.
        let m = parse_err("\"x\ny\",z\n1,2\n3,oops\n");
        assert!(m.contains("line 4, column 2: \"oops\""), "{m}");
    }

    #[test]
    fn lines_and_the_file_are_bounded_while_streamed() {
        let limits = crate::ingest::file::ReadLimits {
            max_bytes: 1 << 20,
            max_line_bytes: 16,
        };
        let table = |text: &str| read_table(Bounded::new(text.as_bytes(), &limits));
        assert!(table("a,b\n1,2\n").is_ok());
        let e = table("a,b\n1,2\n123456789,123456789,1\n").err().unwrap();
        assert!(
            e.to_string()
                .contains("line 3 is 21 bytes long, more than the limit of 16"),
            "{e}"
        );
        let small = crate::ingest::file::ReadLimits {
            max_bytes: 8,
            max_line_bytes: 16,
        };
        let e = read_table(Bounded::new(&b"1,2\n3,4\n5,6\n"[..], &small))
            .err()
            .unwrap();
        assert!(e.to_string().contains("grew beyond the limit of 8"), "{e}");
    }

    #[test]
    fn errors_name_line_and_column() {
        let m = parse_err("a,b\n1,2\n\n3,oops\n");
        assert!(m.contains("line 4, column 2: \"oops\""), "{m}");
        let m = parse_err("1,2\n3\n");
        assert!(m.contains("line 2 has 1 column, but line 1 has 2"), "{m}");
        let m = parse_err("1,2,3\n4,,6\n");
        assert!(m.contains("line 2, column 2: an empty cell"), "{m}");
        assert!(parse_err("a,b\n").contains("no data rows"));
        assert!(parse_err("").contains("no data rows"));
        assert!(parse_err("time_s\n0\n1\n").contains("time axis"));
    }

    #[test]
    fn time_column_gives_the_rate() {
        let mut text = String::from("time,acc\n");
        for i in 0..100 {
            text.push_str(&format!("{:.6},{}\n", f64::from(i) / 12_000.0, i));
        }
        let r = parse_ok(&text);
        assert_eq!(r.channel_names(), ["acc"]);
        assert_eq!(r.channels[0].source, "column 2");
        let rate = r.sample_rate_hz.unwrap();
        assert_eq!(rate.value, 12_000.0);
        assert!(rate.source.starts_with("column time"), "{}", rate.source);
    }

    #[test]
    fn femto_layout_is_recognised() {
        // 39.0625 µs steps written as FEMTO does: integers below 10^5, five significant
        // digits above, and a second boundary.
        let mut text = String::new();
        for i in 0..2560u32 {
            let t = 0.95 + f64::from(i) / 25_600.0;
            let s = 39 + t.floor() as u32;
            let us = (t.fract() * 1e6).round();
            let us = if us < 1e5 {
                format!("{us}")
            } else {
                format!("{:.4e}", us).replace('e', "e+00")
            };
            text.push_str(&format!(
                "9,39,{s},{us},{},{}\n",
                0.001 * f64::from(i),
                -0.5
            ));
        }
        let r = parse_ok(&text);
        assert_eq!(r.channel_names(), ["horiz", "vert"]);
        assert_eq!(r.channels[0].source, "column 5");
        assert_eq!(r.channels[1].source, "column 6");
        assert_eq!(r.len(), 2560);
        assert_eq!(r.sample_rate_hz.unwrap().value, 25_600.0);
        // Six numeric columns that are no clock: plain channels.
        let r = parse_ok("25,1,1,1,1,1\n26,2,2,2,2,2\n");
        assert_eq!(r.channels.len(), 6);
    }

    #[test]
    fn rate_estimation_and_rounding() {
        assert_eq!(round_within(25_601.26, 2.82), 25_600.0);
        assert_eq!(round_within(12_000.000_01, 1e-5), 12_000.0);
        assert_eq!(round_within(2_560.5, 2.5e-6), 2_560.5);
        assert_eq!(round_within(0.333_333, 1e-4), 0.3333);
        // One gap (a lost block) does not move the rate.
        let mut t: Vec<f64> = (0..1000).map(|i| f64::from(i) * 1e-3).collect();
        for x in &mut t[500..] {
            *x += 0.25;
        }
        assert_eq!(rate_from_times(&t), Some(1000.0));
        assert_eq!(rate_from_times(&[1.0, 1.0, 1.0]), None);
        assert_eq!(rate_from_times(&[1.0]), None);
    }

    #[test]
    fn writer_output_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("w.csv");
        write(&path, 1000.0, &["x"], &[&[0.5, f32::MIN_POSITIVE, -3.25e7]]).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().next(), Some("time_s,x"));
        let r = read(&path).unwrap();
        assert_eq!(r.channels[0].samples, [0.5, f32::MIN_POSITIVE, -3.25e7]);
        assert_eq!(r.sample_rate_hz.unwrap().value, 1000.0);
        let e = write(&path, 1000.0, &[" x"], &[&[0.0]]).unwrap_err();
        assert!(matches!(e.kind, WriteErrorKind::InvalidInput(_)), "{e}");
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_text_never_panics(text in "[0-9.,;eE+\\- \\t\\nx#\"]{0,200}") {
            let _ = parse(Path::new("p.csv"), &text);
        }
    }
}
