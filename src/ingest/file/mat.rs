//! MATLAB Level 5 MAT-file reader, written by hand (no MAT crate).
//!
//! Role: turn the `.mat` files of the public bearing datasets (CWRU, MFPT, IMS) into a
//! [`Recording`]. Two layers:
//!
//! 1. [`parse_variables`] reads the file format itself into a general form,
//!    [`MatVariable`]: the 128-byte header (little-endian `IM` and big-endian `MI`), data
//!    elements with their 8-byte padding, the 4-byte *small data element* form,
//!    `miCOMPRESSED` (zlib, inflated with `flate2`), and `miMATRIX` arrays of every numeric
//!    class (all storage types widened to `f64`; an imaginary part is skipped), char arrays
//!    (UTF-8, UTF-16, UTF-32) and struct arrays. Cell arrays, sparse matrices, objects and
//!    function handles are kept as [`MatValue::Skipped`], without error.
//! 2. [`to_recording`] (in [`super::datasets`], the data-set conventions) maps the
//!    variables to channels and metadata, knowing the dataset layouts: CWRU
//!    `Xnnn_DE_time`/`XnnnRPM`, the MFPT `bearing` struct, and any other file's numeric
//!    vectors.
//!
//! This module is the file format only; it knows no data set.
//!
//! Every length read from the file is checked against the bytes actually present before
//! anything is allocated, and inflation is bounded by what a zlib stream of the given size
//! can produce, so a garbled file gives a [`ReadError`] (truncated, corrupt) and never a
//! panic or an absurd allocation.

pub use super::datasets::to_recording;
use super::{ReadError, ReadErrorKind, Recording};
use flate2::read::ZlibDecoder;
use std::fmt;
use std::io::Read;
use std::path::Path;

/// MAT-file data types (the `type` field of a data element tag).
const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;
const MI_UTF16: u32 = 17;
const MI_UTF32: u32 = 18;

/// Length of the file header.
const HEADER_LEN: usize = 128;
/// Arrays nested deeper than this (structs in structs…) are refused: no real file needs
/// it, and it bounds the recursion on a garbled file.
const MAX_DEPTH: usize = 32;
/// Deflate cannot expand data by more than about 1032:1; an inflated size beyond this
/// multiple of the compressed size is a garbled length, refused before allocating.
const MAX_INFLATE_RATIO: usize = 1032;

/// The class of a MATLAB array (the low byte of its array flags).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MatClass {
    /// Cell array (`mxCELL_CLASS`, 1).
    Cell,
    /// Struct array (2).
    Struct,
    /// Object (3).
    Object,
    /// Char array (4).
    Char,
    /// Sparse matrix (5).
    Sparse,
    /// Double precision (6).
    Double,
    /// Single precision (7).
    Single,
    /// Signed 8-bit integer (8).
    Int8,
    /// Unsigned 8-bit integer (9); also logical arrays.
    UInt8,
    /// Signed 16-bit integer (10).
    Int16,
    /// Unsigned 16-bit integer (11).
    UInt16,
    /// Signed 32-bit integer (12).
    Int32,
    /// Unsigned 32-bit integer (13).
    UInt32,
    /// Signed 64-bit integer (14).
    Int64,
    /// Unsigned 64-bit integer (15).
    UInt64,
    /// Any other class code (function handles, opaque objects…).
    Other(u8),
}

impl MatClass {
    fn from_code(code: u8) -> Self {
        match code {
            1 => MatClass::Cell,
            2 => MatClass::Struct,
            3 => MatClass::Object,
            4 => MatClass::Char,
            5 => MatClass::Sparse,
            6 => MatClass::Double,
            7 => MatClass::Single,
            8 => MatClass::Int8,
            9 => MatClass::UInt8,
            10 => MatClass::Int16,
            11 => MatClass::UInt16,
            12 => MatClass::Int32,
            13 => MatClass::UInt32,
            14 => MatClass::Int64,
            15 => MatClass::UInt64,
            other => MatClass::Other(other),
        }
    }

    /// True for the numeric classes (double, single and the integer classes).
    pub fn is_numeric(self) -> bool {
        matches!(
            self,
            MatClass::Double
                | MatClass::Single
                | MatClass::Int8
                | MatClass::UInt8
                | MatClass::Int16
                | MatClass::UInt16
                | MatClass::Int32
                | MatClass::UInt32
                | MatClass::Int64
                | MatClass::UInt64
        )
    }
}

impl fmt::Display for MatClass {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = match self {
            MatClass::Cell => "cell",
            MatClass::Struct => "struct",
            MatClass::Object => "object",
            MatClass::Char => "char",
            MatClass::Sparse => "sparse",
            MatClass::Double => "double",
            MatClass::Single => "single",
            MatClass::Int8 => "int8",
            MatClass::UInt8 => "uint8",
            MatClass::Int16 => "int16",
            MatClass::UInt16 => "uint16",
            MatClass::Int32 => "int32",
            MatClass::UInt32 => "uint32",
            MatClass::Int64 => "int64",
            MatClass::UInt64 => "uint64",
            MatClass::Other(code) => return write!(f, "class {code}"),
        };
        f.write_str(name)
    }
}

/// One MATLAB variable (or struct field) as stored in the file.
#[derive(Debug, Clone, PartialEq)]
pub struct MatVariable {
    /// Variable name; for a struct field, the field name.
    pub name: String,
    /// Array class.
    pub class: MatClass,
    /// Dimensions, as in MATLAB (at least two: `121265×1`).
    pub dims: Vec<usize>,
    /// The array has an imaginary part (not kept: [`MatValue::Numeric`] holds the real
    /// part).
    pub complex: bool,
    /// The array is logical (stored as uint8).
    pub logical: bool,
    /// The contents.
    pub value: MatValue,
}

/// The contents of a [`MatVariable`].
#[derive(Debug, Clone, PartialEq)]
pub enum MatValue {
    /// The real part of a numeric array, in column-major order, widened to `f64` from
    /// whatever storage type the file used.
    Numeric(Vec<f64>),
    /// A char array as text (rows joined by `\n` when it has several).
    Text(String),
    /// A struct array: the field names and, for each element in column-major order, one
    /// value per field in field order.
    Struct {
        /// Field names, in file order.
        field_names: Vec<String>,
        /// Element values: `elements[i][j]` is field `field_names[j]` of element `i`.
        elements: Vec<Vec<MatVariable>>,
    },
    /// Not read: cell arrays, sparse matrices, objects, function handles. The class says
    /// which.
    Skipped,
}

impl MatVariable {
    /// Number of elements (the product of the dimensions).
    pub fn numel(&self) -> usize {
        self.dims
            .iter()
            .fold(1usize, |acc, &d| acc.saturating_mul(d))
    }

    /// Dimensions for a person: `121265×1`.
    pub fn dims_text(&self) -> String {
        let parts: Vec<String> = self.dims.iter().map(usize::to_string).collect();
        parts.join("×")
    }

    /// The real part, when the variable is numeric.
    pub fn numeric(&self) -> Option<&[f64]> {
        match &self.value {
            MatValue::Numeric(v) => Some(v),
            _ => None,
        }
    }

    /// The value of a numeric 1×1 array.
    pub fn scalar(&self) -> Option<f64> {
        match self.numeric() {
            Some([x]) => Some(*x),
            _ => None,
        }
    }

    /// The text of a char array.
    pub fn text(&self) -> Option<&str> {
        match &self.value {
            MatValue::Text(s) => Some(s),
            _ => None,
        }
    }

    /// Field `name` of the first element of a struct array.
    pub fn field(&self, name: &str) -> Option<&MatVariable> {
        match &self.value {
            MatValue::Struct {
                field_names,
                elements,
            } => {
                let j = field_names.iter().position(|f| f == name)?;
                elements.first()?.get(j)
            }
            _ => None,
        }
    }

    /// True for a real, non-logical numeric array with two dimensions, one of them 1.
    pub fn is_real_vector(&self) -> bool {
        self.is_real_signal_class()
            && self.dims.len() == 2
            && (self.dims[0] == 1 || self.dims[1] == 1)
    }

    pub(super) fn is_real_signal_class(&self) -> bool {
        self.class.is_numeric() && !self.complex && !self.logical && self.numeric().is_some()
    }

    /// `X105_DE_time (121265×1 double)`, for messages.
    pub(super) fn describe(&self) -> String {
        format!("{} ({} {})", self.name, self.dims_text(), self.class)
    }
}

// ---------------------------------------------------------------------------------------
// File format
// ---------------------------------------------------------------------------------------

/// The bytes being parsed: the file itself or the stream inflated from one
/// `miCOMPRESSED` element.
struct Src<'a> {
    bytes: &'a [u8],
    big_endian: bool,
    /// `None` for the file; `Some(o)` for the stream inflated from the compressed element
    /// whose tag is at file offset `o`.
    inflated_from: Option<usize>,
    /// Bytes the file's compressed elements may still inflate to, in all.
    budget: &'a std::cell::Cell<usize>,
}

impl<'a> Src<'a> {
    fn u32_at(&self, off: usize) -> Option<u32> {
        let b = self.bytes.get(off..off.checked_add(4)?)?;
        let a = [b[0], b[1], b[2], b[3]];
        Some(if self.big_endian {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        })
    }

    /// Where `off` is, for a person.
    fn at(&self, off: usize) -> String {
        match self.inflated_from {
            None => format!("offset {off}"),
            Some(o) => format!(
                "offset {off} of the data inflated from the compressed element at file offset {o}"
            ),
        }
    }

    /// What ends at `limit`, for a person.
    fn end_of(&self, limit: usize) -> &'static str {
        match (limit >= self.bytes.len(), self.inflated_from.is_some()) {
            (true, false) => "the file",
            (true, true) => "the inflated data",
            (false, _) => "its enclosing array",
        }
    }

    /// Running past `limit` is a truncation when `limit` is the end of the file, and a
    /// contradiction between tags otherwise.
    fn overrun(&self, limit: usize, msg: String) -> ReadErrorKind {
        if limit >= self.bytes.len() && self.inflated_from.is_none() {
            ReadErrorKind::Truncated(msg)
        } else {
            ReadErrorKind::Corrupt(msg)
        }
    }
}

/// One data element: its type and its data bytes.
struct Elem<'a> {
    ty: u32,
    tag_off: usize,
    data_off: usize,
    data: &'a [u8],
    /// Offset of the next element (after the padding).
    next: usize,
}

/// MATLAB's name of a data type, for messages.
fn type_name(ty: u32) -> String {
    let name = match ty {
        MI_INT8 => "miINT8",
        MI_UINT8 => "miUINT8",
        MI_INT16 => "miINT16",
        MI_UINT16 => "miUINT16",
        MI_INT32 => "miINT32",
        MI_UINT32 => "miUINT32",
        MI_SINGLE => "miSINGLE",
        MI_DOUBLE => "miDOUBLE",
        MI_INT64 => "miINT64",
        MI_UINT64 => "miUINT64",
        MI_MATRIX => "miMATRIX",
        MI_COMPRESSED => "miCOMPRESSED",
        MI_UTF8 => "miUTF8",
        MI_UTF16 => "miUTF16",
        MI_UTF32 => "miUTF32",
        other => return format!("data type {other}"),
    };
    name.to_string()
}

/// Size in bytes of one value of a numeric data type.
fn numeric_size(ty: u32) -> Option<usize> {
    match ty {
        MI_INT8 | MI_UINT8 => Some(1),
        MI_INT16 | MI_UINT16 => Some(2),
        MI_INT32 | MI_UINT32 | MI_SINGLE => Some(4),
        MI_DOUBLE | MI_INT64 | MI_UINT64 => Some(8),
        _ => None,
    }
}

/// Puts `prefix` in front of an error message.
fn prefixed(kind: ReadErrorKind, prefix: &str) -> ReadErrorKind {
    match kind {
        ReadErrorKind::Truncated(m) => ReadErrorKind::Truncated(format!("{prefix}{m}")),
        ReadErrorKind::Corrupt(m) => ReadErrorKind::Corrupt(format!("{prefix}{m}")),
        ReadErrorKind::Unsupported(m) => ReadErrorKind::Unsupported(format!("{prefix}{m}")),
        ReadErrorKind::NoSignal(m) => ReadErrorKind::NoSignal(format!("{prefix}{m}")),
        other => other,
    }
}

/// Reads the element whose tag is at `off`; the element must end by `limit`.
fn read_elem<'a>(src: &Src<'a>, off: usize, limit: usize) -> Result<Elem<'a>, ReadErrorKind> {
    let limit = limit.min(src.bytes.len());
    let avail = limit.saturating_sub(off);
    let cut_tag = |have: usize| {
        src.overrun(
            limit,
            format!(
                "{} ends inside the data element tag at {} ({have} of 8 bytes)",
                src.end_of(limit),
                src.at(off)
            ),
        )
    };
    let Some(first) = src.u32_at(off).filter(|_| avail >= 4) else {
        return Err(cut_tag(avail));
    };
    if first >> 16 != 0 {
        // Small data element: byte count in the upper half, type in the lower half, data
        // in the 4 bytes that follow.
        let n = (first >> 16) as usize;
        let ty = first & 0xffff;
        if n > 4 {
            return Err(ReadErrorKind::Corrupt(format!(
                "small data element at {} claims {n} bytes of {}; at most 4 fit",
                src.at(off),
                type_name(ty)
            )));
        }
        if avail < 8 {
            return Err(cut_tag(avail));
        }
        return Ok(Elem {
            ty,
            tag_off: off,
            data_off: off + 4,
            data: &src.bytes[off + 4..off + 4 + n],
            next: off + 8,
        });
    }
    if avail < 8 {
        return Err(cut_tag(avail));
    }
    let ty = first;
    let n = src.u32_at(off + 4).unwrap_or(0) as usize;
    let data_off = off + 8;
    let left = limit - data_off;
    if n > left {
        return Err(src.overrun(
            limit,
            format!(
                "{} element at {} runs past the end of {} (needs {n} bytes at {}, {left} left)",
                type_name(ty),
                src.at(off),
                src.end_of(limit),
                src.at(data_off)
            ),
        ));
    }
    // Compressed elements are not padded; all others are padded to a multiple of 8.
    let pad = if ty == MI_COMPRESSED {
        0
    } else {
        (8 - n % 8) % 8
    };
    Ok(Elem {
        ty,
        tag_off: off,
        data_off,
        data: &src.bytes[data_off..data_off + n],
        next: (data_off + n + pad).min(limit),
    })
}

/// Checks the 128-byte header; returns true for a big-endian file.
fn parse_header(bytes: &[u8]) -> Result<bool, ReadErrorKind> {
    if bytes.is_empty() {
        return Err(ReadErrorKind::Truncated("the file is empty".into()));
    }
    if bytes.len() < HEADER_LEN {
        return Err(ReadErrorKind::Truncated(format!(
            "the file ends inside the 128-byte MAT-file header (it has {} bytes)",
            bytes.len()
        )));
    }
    let big_endian = match &bytes[126..128] {
        b"IM" => false,
        b"MI" => true,
        other => {
            return Err(ReadErrorKind::Corrupt(format!(
                "no endian indicator \"IM\" or \"MI\" at byte 126 (found {:?}): not a MATLAB \
                 Level 5 MAT-file (v4 files are not read)",
                String::from_utf8_lossy(other)
            )));
        }
    };
    let v = [bytes[124], bytes[125]];
    let version = if big_endian {
        u16::from_be_bytes(v)
    } else {
        u16::from_le_bytes(v)
    };
    match version {
        0x0100 => Ok(big_endian),
        0x0200 => Err(ReadErrorKind::Unsupported(
            "MATLAB v7.3 (HDF5) MAT-file; save it with `save -v7` to read it here".into(),
        )),
        other => Err(ReadErrorKind::Corrupt(format!(
            "header version 0x{other:04x} at byte 124, expected 0x0100"
        ))),
    }
}

/// Parses a whole MAT-file (header included) into its variables, in file order.
///
/// Compressed variables are inflated; cell arrays and other unsupported classes come back
/// as [`MatValue::Skipped`].
///
/// # Errors
/// [`ReadErrorKind::Truncated`] when an element runs past the end of the file,
/// [`ReadErrorKind::Corrupt`] for a bad header, contradictory tags or a failed inflation,
/// [`ReadErrorKind::Unsupported`] for v7.3 (HDF5) files. The message says which variable
/// or element and at which byte offset.
pub fn parse_variables(bytes: &[u8]) -> Result<Vec<MatVariable>, ReadErrorKind> {
    parse_variables_within(bytes, &super::ReadLimits::default())
}

/// [`parse_variables`] with the compressed elements inflating to at most
/// `limits.max_bytes` in all.
///
/// # Errors
/// As [`parse_variables`], and [`ReadErrorKind::TooLarge`] beyond the limit.
pub fn parse_variables_within(
    bytes: &[u8],
    limits: &super::ReadLimits,
) -> Result<Vec<MatVariable>, ReadErrorKind> {
    let big_endian = parse_header(bytes)?;
    let budget = std::cell::Cell::new(limits.max_bytes);
    let src = Src {
        bytes,
        big_endian,
        inflated_from: None,
        budget: &budget,
    };
    let mut vars = Vec::new();
    parse_elements(&src, HEADER_LEN, &mut vars, 0)?;
    Ok(vars)
}

/// Parses the top-level elements of `src` from `start` to its end.
fn parse_elements(
    src: &Src<'_>,
    start: usize,
    vars: &mut Vec<MatVariable>,
    depth: usize,
) -> Result<(), ReadErrorKind> {
    let len = src.bytes.len();
    let mut off = start;
    while off < len {
        if len - off < 8 && src.bytes[off..].iter().all(|&b| b == 0) {
            break; // trailing padding
        }
        let e = read_elem(src, off, len).map_err(|k| match peek_name(src, off) {
            Some(name) => prefixed(k, &format!("variable {name}: ")),
            None => k,
        })?;
        match e.ty {
            MI_MATRIX => {
                if let Some(v) = parse_matrix(src, &e, depth, None)? {
                    vars.push(v);
                }
            }
            MI_COMPRESSED => {
                if depth + 1 > MAX_DEPTH {
                    return Err(ReadErrorKind::Unsupported(format!(
                        "compressed elements nested more than {MAX_DEPTH} deep at {}",
                        src.at(off)
                    )));
                }
                let inflated = inflate(src, &e)?;
                let inner = Src {
                    bytes: &inflated,
                    big_endian: src.big_endian,
                    inflated_from: Some(match src.inflated_from {
                        Some(o) => o,
                        None => e.tag_off,
                    }),
                    budget: src.budget,
                };
                parse_elements(&inner, 0, vars, depth + 1)?;
            }
            ty if (MI_INT8..=MI_UTF32).contains(&ty) && ty != 8 && ty != 10 && ty != 11 => {
                // A bare data element at the top level holds no variable: skip it.
            }
            ty => {
                return Err(ReadErrorKind::Corrupt(format!(
                    "unknown data type {ty} in the element tag at {}",
                    src.at(off)
                )));
            }
        }
        off = e.next;
    }
    Ok(())
}

/// Best effort: the name of the variable whose element starts at `off`, from whatever
/// bytes are present (used to name the variable in a truncation message).
fn peek_name(src: &Src<'_>, off: usize) -> Option<String> {
    let ty = src.u32_at(off)?;
    let rest = src.bytes.get(off + 8..)?;
    match ty {
        MI_MATRIX => peek_matrix_name(src.bytes.get(off..)?, src.big_endian, src.budget),
        MI_COMPRESSED => {
            // Inflate the first bytes present, ignoring a stream cut short.
            let mut dec = ZlibDecoder::new(rest);
            let mut buf = vec![0u8; 512];
            let mut got = 0;
            while got < buf.len() {
                match dec.read(&mut buf[got..]) {
                    Ok(0) | Err(_) => break,
                    Ok(k) => got += k,
                }
            }
            buf.truncate(got);
            peek_matrix_name(&buf, src.big_endian, src.budget)
        }
        _ => None,
    }
}

/// The name of the miMATRIX element at the start of `bytes`, when flags, dimensions and
/// name are all present.
fn peek_matrix_name(
    bytes: &[u8],
    big_endian: bool,
    budget: &std::cell::Cell<usize>,
) -> Option<String> {
    let src = Src {
        bytes,
        big_endian,
        inflated_from: None,
        budget,
    };
    if src.u32_at(0)? != MI_MATRIX {
        return None;
    }
    let flags = read_elem(&src, 8, bytes.len()).ok()?;
    let dims = read_elem(&src, flags.next, bytes.len()).ok()?;
    let name = read_elem(&src, dims.next, bytes.len()).ok()?;
    (name.ty == MI_INT8 && !name.data.is_empty()).then(|| decode_name(name.data))
}

/// Inflates a miCOMPRESSED element, refusing sizes its compressed bytes cannot produce.
fn inflate(src: &Src<'_>, e: &Elem<'_>) -> Result<Vec<u8>, ReadErrorKind> {
    let what = format!("compressed element at {}", src.at(e.tag_off));
    let failed =
        |err: std::io::Error| ReadErrorKind::Corrupt(format!("{what}: inflation failed: {err}"));
    let mut dec = ZlibDecoder::new(e.data);
    // The first 8 inflated bytes are the tag of the element inside: it says how much to
    // expect.
    let mut head = [0u8; 8];
    let mut got = 0;
    while got < head.len() {
        match dec.read(&mut head[got..]) {
            Ok(0) => break,
            Ok(k) => got += k,
            Err(err) => return Err(failed(err)),
        }
    }
    if got < 8 {
        return Err(ReadErrorKind::Corrupt(format!(
            "{what}: inflates to only {got} bytes, less than one element tag"
        )));
    }
    let head_src = Src {
        bytes: &head,
        big_endian: src.big_endian,
        inflated_from: None,
        budget: src.budget,
    };
    let first = head_src.u32_at(0).unwrap_or(0);
    let (announced_unpadded, announced) = if first >> 16 != 0 {
        (8, 8)
    } else {
        let n = head_src.u32_at(4).unwrap_or(0) as usize;
        let pad = if first == MI_COMPRESSED {
            0
        } else {
            (8 - n % 8) % 8
        };
        (8 + n, 8 + n + pad)
    };
    let max = e
        .data
        .len()
        .saturating_mul(MAX_INFLATE_RATIO)
        .saturating_add(64);
    if announced > max {
        return Err(ReadErrorKind::Corrupt(format!(
            "{what}: its content announces {announced} bytes, more than {} compressed bytes can \
             inflate to",
            e.data.len()
        )));
    }
    // A bomb inflates to what it announces, within the ratio: the limit on the whole
    // file's inflated bytes is what keeps it from the allocator.
    let left = src.budget.get();
    if announced > left {
        return Err(ReadErrorKind::TooLarge(format!(
            "{what}: its content announces {announced} bytes, beyond the {left} bytes left of \
             the limit on inflated data ({} sets it in MiB)",
            super::MAX_MB_ENV
        )));
    }
    src.budget.set(left - announced);
    let mut out = Vec::with_capacity(announced);
    out.extend_from_slice(&head);
    (&mut dec)
        .take((announced - 8) as u64)
        .read_to_end(&mut out)
        .map_err(failed)?;
    // The element's final padding may be missing from the stream; its data may not.
    if out.len() < announced_unpadded {
        return Err(ReadErrorKind::Corrupt(format!(
            "{what}: inflates to {} bytes, but the element inside announces {announced_unpadded}",
            out.len()
        )));
    }
    // Read the rest of the stream (normally only the checksum), so that a damaged stream
    // is noticed. Bounded by the compression ratio; nothing is kept.
    let extra = std::io::copy(&mut dec, &mut std::io::sink()).map_err(failed)?;
    if extra > 0 {
        return Err(ReadErrorKind::Corrupt(format!(
            "{what}: inflates to {} bytes, more than the {announced} the element inside \
             announces",
            out.len() as u64 + extra
        )));
    }
    Ok(out)
}

/// Decodes an array name (ASCII; trailing NULs dropped).
fn decode_name(data: &[u8]) -> String {
    let end = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    String::from_utf8_lossy(&data[..end]).into_owned()
}

/// Context of a struct field being parsed: the struct's name and the field's name.
struct FieldCtx<'n> {
    parent: &'n str,
    field: &'n str,
}

/// Parses a miMATRIX element. `field` is set for a struct field (whose name element is
/// empty). Returns `None` for an empty element (as MATLAB writes for empty cells).
fn parse_matrix(
    src: &Src<'_>,
    e: &Elem<'_>,
    depth: usize,
    field: Option<&FieldCtx<'_>>,
) -> Result<Option<MatVariable>, ReadErrorKind> {
    if e.data.is_empty() {
        return Ok(None);
    }
    let end = e.data_off + e.data.len();
    let pending = match field {
        Some(f) => format!("variable {}.{}: ", f.parent, f.field),
        None => format!("variable at {}: ", src.at(e.tag_off)),
    };
    if depth > MAX_DEPTH {
        return Err(ReadErrorKind::Unsupported(format!(
            "{pending}arrays nested more than {MAX_DEPTH} deep are not read"
        )));
    }
    let be = src.big_endian;

    // Array flags.
    let flags = read_elem(src, e.data_off, end).map_err(|k| prefixed(k, &pending))?;
    if flags.ty != MI_UINT32 || flags.data.len() != 8 {
        return Err(ReadErrorKind::Corrupt(format!(
            "{pending}array flags at {} must be an 8-byte miUINT32 element, found {} of {} bytes",
            src.at(flags.tag_off),
            type_name(flags.ty),
            flags.data.len()
        )));
    }
    let word = src.u32_at(flags.data_off).unwrap_or(0);
    let class = MatClass::from_code((word & 0xff) as u8);
    let complex = word & 0x0800 != 0;
    let logical = word & 0x0200 != 0;

    // Dimensions.
    let dims_el = read_elem(src, flags.next, end).map_err(|k| prefixed(k, &pending))?;
    if dims_el.ty != MI_INT32 || !dims_el.data.len().is_multiple_of(4) || dims_el.data.is_empty() {
        return Err(ReadErrorKind::Corrupt(format!(
            "{pending}dimensions at {} must be a miINT32 element, found {} of {} bytes",
            src.at(dims_el.tag_off),
            type_name(dims_el.ty),
            dims_el.data.len()
        )));
    }
    let mut dims = Vec::with_capacity(dims_el.data.len() / 4);
    for c in dims_el.data.chunks_exact(4) {
        let a = [c[0], c[1], c[2], c[3]];
        let d = if be {
            i32::from_be_bytes(a)
        } else {
            i32::from_le_bytes(a)
        };
        let Ok(d) = usize::try_from(d) else {
            return Err(ReadErrorKind::Corrupt(format!(
                "{pending}negative dimension {d} at {}",
                src.at(dims_el.data_off)
            )));
        };
        dims.push(d);
    }
    let numel = dims
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| {
            ReadErrorKind::Corrupt(format!(
                "{pending}dimensions {dims:?} at {} overflow",
                src.at(dims_el.data_off)
            ))
        })?;

    // Name (empty for struct fields, whose names come from the struct).
    let name_el = read_elem(src, dims_el.next, end).map_err(|k| prefixed(k, &pending))?;
    if name_el.ty != MI_INT8 && name_el.ty != MI_UINT8 && name_el.ty != MI_UTF8 {
        return Err(ReadErrorKind::Corrupt(format!(
            "{pending}array name at {} must be a miINT8 element, found {}",
            src.at(name_el.tag_off),
            type_name(name_el.ty)
        )));
    }
    let stored_name = decode_name(name_el.data);
    let (name, path_name) = match field {
        Some(f) => (f.field.to_string(), format!("{}.{}", f.parent, f.field)),
        None => (stored_name.clone(), stored_name),
    };
    let lbl = format!("variable {path_name}");
    let pre = format!("{lbl}: ");
    let mut off = name_el.next;

    let value = if class.is_numeric() {
        let values = if off >= end && numel == 0 {
            Vec::new()
        } else {
            let real = read_elem(src, off, end).map_err(|k| prefixed(k, &pre))?;
            off = real.next;
            let values = widen(src, &real).map_err(|k| prefixed(k, &pre))?;
            if values.len() != numel {
                return Err(ReadErrorKind::Corrupt(format!(
                    "{pre}dimensions {} say {numel} values, the real part at {} holds {}",
                    dims_text(&dims),
                    src.at(real.tag_off),
                    values.len()
                )));
            }
            values
        };
        if complex {
            // The imaginary part is not kept, but its tag must make sense.
            read_elem(src, off, end).map_err(|k| prefixed(k, &format!("{pre}imaginary part: ")))?;
        }
        MatValue::Numeric(values)
    } else {
        match class {
            MatClass::Char => {
                let text = if off >= end {
                    String::new()
                } else {
                    let el = read_elem(src, off, end).map_err(|k| prefixed(k, &pre))?;
                    decode_text(src, &el, &dims).map_err(|k| prefixed(k, &pre))?
                };
                MatValue::Text(text)
            }
            MatClass::Struct => parse_struct(src, off, end, numel, depth, &path_name, &pre)?,
            _ => MatValue::Skipped,
        }
    };
    Ok(Some(MatVariable {
        name,
        class,
        dims,
        complex,
        logical,
        value,
    }))
}

/// `121265×1`.
fn dims_text(dims: &[usize]) -> String {
    let parts: Vec<String> = dims.iter().map(usize::to_string).collect();
    parts.join("×")
}

/// Parses the part of a struct array after its name: field name length, field names and
/// one miMATRIX per field per element.
fn parse_struct(
    src: &Src<'_>,
    mut off: usize,
    end: usize,
    numel: usize,
    depth: usize,
    name: &str,
    pre: &str,
) -> Result<MatValue, ReadErrorKind> {
    let len_el = read_elem(src, off, end).map_err(|k| prefixed(k, pre))?;
    let field_len = match (len_el.ty, len_el.data.len()) {
        (MI_INT32, 4) => src.u32_at(len_el.data_off).unwrap_or(0) as usize,
        (ty, n) => {
            return Err(ReadErrorKind::Corrupt(format!(
                "{pre}field name length at {} must be one miINT32, found {} of {n} bytes",
                src.at(len_el.tag_off),
                type_name(ty)
            )));
        }
    };
    let names_el = read_elem(src, len_el.next, end).map_err(|k| prefixed(k, pre))?;
    if names_el.ty != MI_INT8 && names_el.ty != MI_UINT8 {
        return Err(ReadErrorKind::Corrupt(format!(
            "{pre}field names at {} must be a miINT8 element, found {}",
            src.at(names_el.tag_off),
            type_name(names_el.ty)
        )));
    }
    let n_bytes = names_el.data.len();
    if n_bytes > 0 && (field_len == 0 || !n_bytes.is_multiple_of(field_len)) {
        return Err(ReadErrorKind::Corrupt(format!(
            "{pre}{n_bytes} bytes of field names at {} are not a multiple of the field name \
             length {field_len}",
            src.at(names_el.tag_off)
        )));
    }
    let field_names: Vec<String> = if n_bytes == 0 {
        Vec::new()
    } else {
        names_el.data.chunks(field_len).map(decode_name).collect()
    };
    off = names_el.next;
    let mut elements = Vec::new();
    if !field_names.is_empty() {
        // Each field of each element takes at least one 8-byte tag: the loop ends with an
        // error when the bytes run out, whatever the dimensions claim.
        for _ in 0..numel {
            let mut values = Vec::with_capacity(field_names.len());
            for field in &field_names {
                let ctx = FieldCtx {
                    parent: name,
                    field,
                };
                let fpre = format!("variable {name}.{field}: ");
                let el = read_elem(src, off, end).map_err(|k| prefixed(k, &fpre))?;
                if el.ty != MI_MATRIX {
                    return Err(ReadErrorKind::Corrupt(format!(
                        "{fpre}expected a miMATRIX element at {}, found {}",
                        src.at(el.tag_off),
                        type_name(el.ty)
                    )));
                }
                let v =
                    parse_matrix(src, &el, depth + 1, Some(&ctx))?.unwrap_or_else(|| MatVariable {
                        name: field.clone(),
                        class: MatClass::Double,
                        dims: vec![0, 0],
                        complex: false,
                        logical: false,
                        value: MatValue::Numeric(Vec::new()),
                    });
                values.push(v);
                off = el.next;
            }
            elements.push(values);
        }
    }
    Ok(MatValue::Struct {
        field_names,
        elements,
    })
}

/// Widens the values of a numeric data element to `f64`.
fn widen(src: &Src<'_>, e: &Elem<'_>) -> Result<Vec<f64>, ReadErrorKind> {
    let Some(size) = numeric_size(e.ty) else {
        return Err(ReadErrorKind::Corrupt(format!(
            "numeric data at {} has non-numeric type {}",
            src.at(e.tag_off),
            type_name(e.ty)
        )));
    };
    if !e.data.len().is_multiple_of(size) {
        return Err(ReadErrorKind::Corrupt(format!(
            "{} bytes of {} at {} are not a whole number of values",
            e.data.len(),
            type_name(e.ty),
            src.at(e.tag_off)
        )));
    }
    let d = e.data;
    let be = src.big_endian;
    macro_rules! conv {
        ($t:ty, $n:expr) => {
            if be {
                d.chunks_exact($n)
                    .map(|c| {
                        let mut a = [0u8; $n];
                        a.copy_from_slice(c);
                        <$t>::from_be_bytes(a) as f64
                    })
                    .collect()
            } else {
                d.chunks_exact($n)
                    .map(|c| {
                        let mut a = [0u8; $n];
                        a.copy_from_slice(c);
                        <$t>::from_le_bytes(a) as f64
                    })
                    .collect()
            }
        };
    }
    Ok(match e.ty {
        MI_INT8 => d.iter().map(|&b| f64::from(b as i8)).collect(),
        MI_UINT8 => d.iter().map(|&b| f64::from(b)).collect(),
        MI_INT16 => conv!(i16, 2),
        MI_UINT16 => conv!(u16, 2),
        MI_INT32 => conv!(i32, 4),
        MI_UINT32 => conv!(u32, 4),
        MI_SINGLE => conv!(f32, 4),
        MI_INT64 => conv!(i64, 8),
        MI_UINT64 => conv!(u64, 8),
        _ => conv!(f64, 8),
    })
}

/// Decodes the data of a char array; several rows are joined by `\n`.
fn decode_text(src: &Src<'_>, e: &Elem<'_>, dims: &[usize]) -> Result<String, ReadErrorKind> {
    let be = src.big_endian;
    let chars: Vec<char> = match e.ty {
        MI_UTF8 | MI_INT8 | MI_UINT8 => String::from_utf8_lossy(e.data).chars().collect(),
        MI_UINT16 | MI_UTF16 | MI_INT16 => {
            let units = e.data.chunks_exact(2).map(|c| {
                if be {
                    u16::from_be_bytes([c[0], c[1]])
                } else {
                    u16::from_le_bytes([c[0], c[1]])
                }
            });
            char::decode_utf16(units)
                .map(|r| r.unwrap_or(char::REPLACEMENT_CHARACTER))
                .collect()
        }
        MI_UTF32 | MI_UINT32 | MI_INT32 => e
            .data
            .chunks_exact(4)
            .map(|c| {
                let a = [c[0], c[1], c[2], c[3]];
                let u = if be {
                    u32::from_be_bytes(a)
                } else {
                    u32::from_le_bytes(a)
                };
                char::from_u32(u).unwrap_or(char::REPLACEMENT_CHARACTER)
            })
            .collect(),
        ty => {
            return Err(ReadErrorKind::Corrupt(format!(
                "char data at {} has type {}",
                src.at(e.tag_off),
                type_name(ty)
            )));
        }
    };
    // Column-major storage: rebuild rows when there are several.
    if let [rows, cols] = *dims
        && rows > 1
        && rows.checked_mul(cols) == Some(chars.len())
    {
        let lines: Vec<String> = (0..rows)
            .map(|r| (0..cols).map(|c| chars[r + c * rows]).collect())
            .collect();
        return Ok(lines.join("\n"));
    }
    Ok(chars.into_iter().collect())
}

// ---------------------------------------------------------------------------------------
// Reading a file
// ---------------------------------------------------------------------------------------

/// Reads a MAT-file recording (see [`to_recording`] for how variables become channels).
///
/// # Errors
/// [`ReadError`] naming the file: unreadable, truncated, corrupt, unsupported, or holding
/// no signal.
pub fn read(path: &Path) -> Result<Recording, ReadError> {
    read_within(path, &super::ReadLimits::from_env())
}

/// [`read`] within `limits`.
///
/// # Errors
/// As [`read`], and [`ReadErrorKind::TooLarge`] for a file or an inflated content beyond
/// the limits.
pub fn read_within(path: &Path, limits: &super::ReadLimits) -> Result<Recording, ReadError> {
    let bytes = limits
        .read_file(path)
        .map_err(|k| ReadError::new(path, k))?;
    let vars = parse_variables_within(&bytes, limits).map_err(|k| ReadError::new(path, k))?;
    to_recording(path, &vars)
}

#[cfg(test)]
mod tests {
    use super::*;
    use flate2::Compression;
    use flate2::write::ZlibEncoder;
    use std::io::Write;

    /// Builds MAT-files in either byte order.
    struct W {
        be: bool,
    }

    impl W {
        fn u32(&self, x: u32) -> [u8; 4] {
            if self.be {
                x.to_be_bytes()
            } else {
                x.to_le_bytes()
            }
        }

        fn header(&self) -> Vec<u8> {
            let mut h = b"MATLAB 5.0 MAT-file, Platform: test".to_vec();
            h.resize(116, b' ');
            h.extend_from_slice(&[0; 8]);
            if self.be {
                h.extend_from_slice(&0x0100u16.to_be_bytes());
                h.extend_from_slice(b"MI");
            } else {
                h.extend_from_slice(&0x0100u16.to_le_bytes());
                h.extend_from_slice(b"IM");
            }
            h
        }

        /// A normal element: tag, data, padding.
        fn elem(&self, ty: u32, data: &[u8]) -> Vec<u8> {
            let mut v = self.u32(ty).to_vec();
            v.extend_from_slice(&self.u32(data.len() as u32));
            v.extend_from_slice(data);
            v.resize(v.len().div_ceil(8) * 8, 0);
            v
        }

        /// A small data element (at most 4 bytes).
        fn small(&self, ty: u32, data: &[u8]) -> Vec<u8> {
            assert!(data.len() <= 4);
            let mut v = self.u32(((data.len() as u32) << 16) | ty).to_vec();
            let mut d = data.to_vec();
            d.resize(4, 0);
            v.extend_from_slice(&d);
            v
        }

        fn int32s(&self, xs: &[i32]) -> Vec<u8> {
            xs.iter().flat_map(|&x| self.u32(x as u32)).collect()
        }

        fn doubles(&self, xs: &[f64]) -> Vec<u8> {
            xs.iter()
                .flat_map(|&x| {
                    if self.be {
                        x.to_be_bytes()
                    } else {
                        x.to_le_bytes()
                    }
                })
                .collect()
        }

        /// A miMATRIX with the given class code, dims, name and elements after the name.
        fn matrix(
            &self,
            class: u32,
            flags: u32,
            dims: &[i32],
            name: &str,
            rest: &[Vec<u8>],
        ) -> Vec<u8> {
            let mut body = self.elem(MI_UINT32, &[self.u32(class | flags), self.u32(0)].concat());
            body.extend(self.elem(MI_INT32, &self.int32s(dims)));
            body.extend(self.elem(MI_INT8, name.as_bytes()));
            for r in rest {
                body.extend_from_slice(r);
            }
            self.elem(MI_MATRIX, &body)
        }

        fn double_vec(&self, name: &str, xs: &[f64]) -> Vec<u8> {
            self.matrix(
                6,
                0,
                &[xs.len() as i32, 1],
                name,
                &[self.elem(MI_DOUBLE, &self.doubles(xs))],
            )
        }

        fn compressed(&self, inner: &[u8]) -> Vec<u8> {
            let mut enc = ZlibEncoder::new(Vec::new(), Compression::default());
            enc.write_all(inner).unwrap();
            let z = enc.finish().unwrap();
            let mut v = self.u32(MI_COMPRESSED).to_vec();
            v.extend_from_slice(&self.u32(z.len() as u32));
            v.extend_from_slice(&z); // not padded
            v
        }

        fn file(&self, elements: &[Vec<u8>]) -> Vec<u8> {
            let mut f = self.header();
            for e in elements {
                f.extend_from_slice(e);
            }
            f
        }
    }

    const LE: W = W { be: false };
    const BE: W = W { be: true };

    fn ramp(n: usize) -> Vec<f64> {
        (0..n).map(|i| i as f64 * 0.5 - 3.0).collect()
    }

    fn rec(name: &str, bytes: &[u8]) -> Result<Recording, ReadError> {
        let path = Path::new(name);
        let vars = parse_variables(bytes).map_err(|k| ReadError::new(path, k))?;
        to_recording(path, &vars)
    }

    #[test]
    fn every_numeric_type_is_widened_in_both_byte_orders() {
        for w in [LE, BE] {
            let real =
                |ty: u32, bytes: Vec<u8>| w.matrix(6, 0, &[1, 2], "v", &[w.elem(ty, &bytes)]);
            let be = w.be;
            let pair = |a: Vec<u8>, b: Vec<u8>| [a, b].concat();
            let cases: Vec<(Vec<u8>, [f64; 2])> = vec![
                (real(MI_INT8, vec![0xff, 5]), [-1.0, 5.0]),
                (real(MI_UINT8, vec![0xff, 5]), [255.0, 5.0]),
                (
                    real(
                        MI_INT16,
                        pair(
                            if be {
                                (-2i16).to_be_bytes().to_vec()
                            } else {
                                (-2i16).to_le_bytes().to_vec()
                            },
                            if be {
                                300i16.to_be_bytes().to_vec()
                            } else {
                                300i16.to_le_bytes().to_vec()
                            },
                        ),
                    ),
                    [-2.0, 300.0],
                ),
                (
                    real(
                        MI_UINT16,
                        pair(
                            if be {
                                65535u16.to_be_bytes().to_vec()
                            } else {
                                65535u16.to_le_bytes().to_vec()
                            },
                            vec![0, 0],
                        ),
                    ),
                    [65535.0, 0.0],
                ),
                (real(MI_INT32, w.int32s(&[-70000, 7])), [-70000.0, 7.0]),
                (
                    real(
                        MI_UINT32,
                        pair(w.u32(4_000_000_000).to_vec(), w.u32(1).to_vec()),
                    ),
                    [4e9, 1.0],
                ),
                (
                    real(
                        MI_SINGLE,
                        pair(
                            if be {
                                1.5f32.to_be_bytes().to_vec()
                            } else {
                                1.5f32.to_le_bytes().to_vec()
                            },
                            if be {
                                (-0.25f32).to_be_bytes().to_vec()
                            } else {
                                (-0.25f32).to_le_bytes().to_vec()
                            },
                        ),
                    ),
                    [1.5, -0.25],
                ),
                (real(MI_DOUBLE, w.doubles(&[0.1, -2e300])), [0.1, -2e300]),
                (
                    real(
                        MI_INT64,
                        pair(
                            if be {
                                (-5i64).to_be_bytes().to_vec()
                            } else {
                                (-5i64).to_le_bytes().to_vec()
                            },
                            if be {
                                (1i64 << 40).to_be_bytes().to_vec()
                            } else {
                                (1i64 << 40).to_le_bytes().to_vec()
                            },
                        ),
                    ),
                    [-5.0, (1u64 << 40) as f64],
                ),
                (
                    real(
                        MI_UINT64,
                        pair(
                            if be {
                                u64::MAX.to_be_bytes().to_vec()
                            } else {
                                u64::MAX.to_le_bytes().to_vec()
                            },
                            vec![0; 8],
                        ),
                    ),
                    [u64::MAX as f64, 0.0],
                ),
            ];
            for (m, want) in cases {
                let vars = parse_variables(&w.file(&[m])).unwrap();
                assert_eq!(vars[0].numeric().unwrap(), want, "be={}", w.be);
                assert_eq!(vars[0].dims, [1, 2]);
            }
        }
    }

    #[test]
    fn small_element_real_part_like_cwru_rpm() {
        for w in [LE, BE] {
            let rpm = if w.be {
                1797u16.to_be_bytes()
            } else {
                1797u16.to_le_bytes()
            };
            let m = w.matrix(6, 0, &[1, 1], "X105RPM", &[w.small(MI_UINT16, &rpm)]);
            let vars = parse_variables(&w.file(&[m])).unwrap();
            assert_eq!(vars[0].name, "X105RPM");
            assert_eq!(vars[0].class, MatClass::Double);
            assert_eq!(vars[0].scalar(), Some(1797.0));
        }
    }

    #[test]
    fn cwru_mapping_and_record_number_selection() {
        let w = LE;
        let rpm = |n: &str, v: u16| {
            w.matrix(
                6,
                0,
                &[1, 1],
                &format!("X{n}RPM"),
                &[w.small(MI_UINT16, &v.to_le_bytes())],
            )
        };
        let sig =
            |n: &str, k: &str, len: usize| w.double_vec(&format!("X{n}_{k}_time"), &ramp(len));
        // 99.mat carrying the X098 arrays too: X099 only, plain names, its own RPM.
        let f = w.file(&[
            sig("098", "DE", 40),
            sig("098", "FE", 40),
            rpm("098", 1772),
            sig("099", "DE", 50),
            sig("099", "FE", 50),
            rpm("099", 1750),
        ]);
        let r = rec("99.mat", &f).unwrap();
        assert_eq!(r.channel_names(), ["DE", "FE"]);
        assert_eq!(r.channels[0].source, "variable X099_DE_time");
        assert_eq!(r.len(), 50);
        assert_eq!(r.shaft_speed_rpm.as_ref().unwrap().value, 1750.0);
        assert_eq!(
            r.shaft_speed_rpm.as_ref().unwrap().source,
            "variable X099RPM"
        );
        assert!(r.sample_rate_hz.is_none());
        // No prefix matches and several exist: all, prefixed, no speed; lengths differ.
        let e = rec("other.mat", &f).unwrap_err();
        assert!(matches!(e.kind, ReadErrorKind::Unsupported(_)), "{e}");
        let f2 = w.file(&[sig("098", "DE", 40), sig("099", "DE", 40), rpm("099", 1750)]);
        let r = rec("other.mat", &f2).unwrap();
        assert_eq!(r.channel_names(), ["X098_DE", "X099_DE"]);
        assert!(r.shaft_speed_rpm.is_none());
        // 3001.mat holding X056: the only prefix; an RPM of another prefix is ignored.
        let f3 = w.file(&[sig("056", "DE", 30), rpm("057", 1797)]);
        let r = rec("3001.mat", &f3).unwrap();
        assert_eq!(r.channel_names(), ["DE"]);
        assert_eq!(r.channels[0].source, "variable X056_DE_time");
        assert!(r.shaft_speed_rpm.is_none());
        // Leading zeros and suffixes of the file stem.
        let r = rec("dir/56_0.mat", &f3).unwrap();
        assert_eq!(r.channel_names(), ["DE"]);
    }

    #[test]
    fn compressed_struct_like_mfpt() {
        let w = LE;
        let names: Vec<u8> = ["rate", "load", "gs", "sr"]
            .iter()
            .flat_map(|n| {
                let mut b = n.as_bytes().to_vec();
                b.resize(5, 0);
                b
            })
            .collect();
        let field = |class: u32, dims: &[i32], real: Vec<u8>| w.matrix(class, 0, dims, "", &[real]);
        let gs = ramp(100);
        let s = w.matrix(
            2,
            0,
            &[1, 1],
            "bearing",
            &[
                w.small(MI_INT32, &5i32.to_le_bytes()),
                w.elem(MI_INT8, &names),
                field(9, &[1, 1], w.small(MI_UINT8, &[25])),
                field(4, &[1, 1], w.small(MI_UTF8, b"0")),
                field(6, &[100, 1], w.elem(MI_DOUBLE, &w.doubles(&gs))),
                field(11, &[1, 1], w.small(MI_UINT16, &48828u16.to_le_bytes())),
            ],
        );
        let bpfo = w.matrix(
            6,
            0,
            &[1, 1],
            "BPFO",
            &[w.elem(MI_DOUBLE, &w.doubles(&[81.125]))],
        );
        let f = w.file(&[w.compressed(&s), w.compressed(&bpfo)]);
        let vars = parse_variables(&f).unwrap();
        assert_eq!(vars.len(), 2);
        let b = &vars[0];
        assert_eq!(b.class, MatClass::Struct);
        assert_eq!(b.field("load").unwrap().text(), Some("0"));
        assert_eq!(b.field("sr").unwrap().scalar(), Some(48828.0));
        let r = rec("InnerRaceFault_vload_1.mat", &f).unwrap();
        assert_eq!(r.channel_names(), ["gs"]);
        assert_eq!(r.sample_rate_hz.as_ref().unwrap().value, 48828.0);
        assert_eq!(
            r.sample_rate_hz.as_ref().unwrap().source,
            "struct field bearing.sr"
        );
        let speed = r.shaft_speed_rpm.as_ref().unwrap();
        assert_eq!(speed.value, 1500.0);
        assert_eq!(speed.source, "struct field bearing.rate (25 Hz)");
        assert_eq!(r.channels[0].samples[3], gs[3] as f32);
    }

    #[test]
    fn char_arrays_cells_and_complex() {
        for w in [LE, BE] {
            let utf16: Vec<u8> = "héllo"
                .encode_utf16()
                .flat_map(|u| {
                    if w.be {
                        u.to_be_bytes()
                    } else {
                        u.to_le_bytes()
                    }
                })
                .collect();
            let text = w.matrix(4, 0, &[1, 5], "label", &[w.elem(MI_UINT16, &utf16)]);
            let rows = w.matrix(4, 0, &[2, 2], "rows", &[w.elem(MI_UTF8, b"acbd")]);
            let cell = w.matrix(
                1,
                0,
                &[1, 2],
                "c",
                &[w.elem(MI_MATRIX, &[]), w.double_vec("", &[1.0])],
            );
            let cplx = w.matrix(
                6,
                0x0800,
                &[20, 1],
                "z",
                &[
                    w.elem(MI_DOUBLE, &w.doubles(&ramp(20))),
                    w.elem(MI_DOUBLE, &w.doubles(&[9.0; 20])),
                ],
            );
            let sig = w.double_vec("sig", &ramp(20));
            let vars = parse_variables(&w.file(&[text, rows, cell, cplx, sig])).unwrap();
            assert_eq!(vars[0].text(), Some("héllo"));
            assert_eq!(vars[1].text(), Some("ab\ncd"));
            assert_eq!(vars[2].value, MatValue::Skipped);
            assert_eq!(vars[2].class, MatClass::Cell);
            assert!(vars[3].complex);
            assert_eq!(vars[3].numeric().unwrap(), ramp(20));
            // Generic mapping: the complex vector is not a channel, the real one is.
            let r = to_recording(Path::new("x.mat"), &vars).unwrap();
            assert_eq!(r.channel_names(), ["sig"]);
        }
    }

    #[test]
    fn generic_matrices_give_channels() {
        let w = LE;
        let cols: Vec<f64> = (0..60).map(f64::from).collect(); // 20×3, column-major
        let m = w.matrix(
            6,
            0,
            &[20, 3],
            "data",
            &[w.elem(MI_DOUBLE, &w.doubles(&cols))],
        );
        let wide = w.matrix(
            6,
            0,
            &[3, 20],
            "wide",
            &[w.elem(MI_DOUBLE, &w.doubles(&cols))],
        );
        let short = w.double_vec("coeffs", &ramp(17));
        let scalar = w.double_vec("fs", &[20000.0]);
        let vars = parse_variables(&w.file(&[m, wide, short, scalar])).unwrap();
        let r = to_recording(Path::new("OF.mat"), &vars).unwrap();
        assert_eq!(
            r.channel_names(),
            [
                "data[0]", "data[1]", "data[2]", "wide[0]", "wide[1]", "wide[2]"
            ]
        );
        assert_eq!(r.channels[1].samples[0], 20.0);
        assert_eq!(r.channels[1].source, "variable data(:,2)");
        assert_eq!(r.channels[4].samples[..2], [1.0, 4.0]);
        assert_eq!(r.channels[4].source, "variable wide(2,:)");
        assert!(r.sample_rate_hz.is_none());
    }

    #[test]
    fn no_signal_lists_the_variables() {
        let w = LE;
        let f = w.file(&[w.double_vec("fs", &[1.0]), w.double_vec("short", &ramp(15))]);
        let e = rec("x.mat", &f).unwrap_err();
        assert!(matches!(e.kind, ReadErrorKind::NoSignal(_)));
        let msg = e.to_string();
        assert!(
            msg.contains("x.mat") && msg.contains("fs (1×1 double)"),
            "{msg}"
        );
        let e = rec("empty.mat", &w.header()).unwrap_err();
        assert!(e.to_string().contains("no variables"), "{e}");
    }

    #[test]
    fn header_problems() {
        let h = LE.header();
        assert!(matches!(
            parse_variables(&[]),
            Err(ReadErrorKind::Truncated(_))
        ));
        assert!(matches!(
            parse_variables(&h[..100]),
            Err(ReadErrorKind::Truncated(_))
        ));
        let mut bad = h.clone();
        bad[126..128].copy_from_slice(b"XX");
        assert!(matches!(
            parse_variables(&bad),
            Err(ReadErrorKind::Corrupt(_))
        ));
        let mut v73 = h.clone();
        v73[124..126].copy_from_slice(&0x0200u16.to_le_bytes());
        assert!(matches!(
            parse_variables(&v73),
            Err(ReadErrorKind::Unsupported(_))
        ));
        let mut ver = h;
        ver[124] = 7;
        assert!(matches!(
            parse_variables(&ver),
            Err(ReadErrorKind::Corrupt(_))
        ));
    }

    #[test]
    fn truncation_names_the_variable_and_offsets() {
        let w = LE;
        let f = w.file(&[w.double_vec("X105_DE_time", &ramp(1000))]);
        let e = parse_variables(&f[..900]).unwrap_err();
        let ReadErrorKind::Truncated(msg) = e else {
            panic!("{e}")
        };
        assert_eq!(
            msg,
            "variable X105_DE_time: miMATRIX element at offset 128 runs past the end of the \
             file (needs 8064 bytes at offset 136, 764 left)"
        );
        // Cut inside a compressed element: the name is peeked from the partial stream.
        let z = w.file(&[w.compressed(&w.double_vec("data", &ramp(1000)))]);
        let e = parse_variables(&z[..z.len() - 10]).unwrap_err();
        assert!(
            matches!(&e, ReadErrorKind::Truncated(m) if m.starts_with("variable data: miCOMPRESSED")),
            "{e}"
        );
        // Cut inside a tag.
        let e = parse_variables(&f[..131]).unwrap_err();
        assert!(
            matches!(&e, ReadErrorKind::Truncated(m) if m.contains("3 of 8 bytes")),
            "{e}"
        );
    }

    #[test]
    fn absurd_lengths_are_refused_before_allocating() {
        let w = LE;
        // A tag claiming 4 GB.
        let mut f = w.header();
        f.extend_from_slice(&w.u32(MI_MATRIX));
        f.extend_from_slice(&w.u32(u32::MAX));
        f.extend_from_slice(&[0; 64]);
        assert!(matches!(
            parse_variables(&f),
            Err(ReadErrorKind::Truncated(_))
        ));
        // A compressed element whose content claims 4 GB.
        let mut inner = w.u32(MI_MATRIX).to_vec();
        inner.extend_from_slice(&w.u32(0xffff_fff0));
        let f = w.file(&[w.compressed(&inner)]);
        let e = parse_variables(&f).unwrap_err();
        assert!(
            matches!(&e, ReadErrorKind::Corrupt(m) if m.contains("announces")),
            "{e}"
        );
        // Dimensions claiming 2^31 × 2^31 struct elements with one field: the bytes run out.
        let names = w.elem(MI_INT8, b"a\0\0\0");
        let s = w.matrix(
            2,
            0,
            &[i32::MAX, i32::MAX],
            "s",
            &[w.small(MI_INT32, &4i32.to_le_bytes()), names],
        );
        assert!(parse_variables(&w.file(&[s])).is_err());
        // Numeric dims disagreeing with the data.
        let m = w.matrix(
            6,
            0,
            &[i32::MAX, 4],
            "m",
            &[w.elem(MI_DOUBLE, &w.doubles(&[1.0]))],
        );
        assert!(matches!(
            parse_variables(&w.file(&[m])),
            Err(ReadErrorKind::Corrupt(_))
        ));
    }

    #[test]
    fn compressed_big_endian_vector() {
        let w = BE;
        let x = ramp(300);
        let f = w.file(&[w.compressed(&w.double_vec("data", &x))]);
        let r = rec("OF.mat", &f).unwrap();
        assert_eq!(r.channel_names(), ["data"]);
        assert_eq!(
            r.channels[0].samples,
            x.iter().map(|&v| v as f32).collect::<Vec<_>>()
        );
    }

    #[test]
    fn damaged_deflate_stream_is_corrupt() {
        let w = LE;
        let mut f = w.file(&[w.compressed(&w.double_vec("data", &ramp(5000)))]);
        let mid = f.len() / 2;
        f[mid] ^= 0xa5;
        let e = parse_variables(&f).unwrap_err();
        assert!(
            matches!(&e, ReadErrorKind::Corrupt(m) if m.contains("compressed element at offset 128")),
            "{e}"
        );
    }

    #[test]
    fn deep_nesting_is_refused() {
        let w = LE;
        let mut m = w.double_vec("", &[1.0]);
        for _ in 0..40 {
            m = w.matrix(
                2,
                0,
                &[1, 1],
                "s",
                &[
                    w.small(MI_INT32, &2i32.to_le_bytes()),
                    w.elem(MI_INT8, b"a\0"),
                    m,
                ],
            );
        }
        assert!(matches!(
            parse_variables(&w.file(&[m])),
            Err(ReadErrorKind::Unsupported(_))
        ));
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_after_a_header_never_panic(body in proptest::collection::vec(proptest::num::u8::ANY, 0..600)) {
            let mut f = LE.header();
            f.extend_from_slice(&body);
            let _ = parse_variables(&f);
        }

        #[test]
        fn flipped_bytes_in_a_valid_file_never_panic(pos in 0usize..2000, val in proptest::num::u8::ANY, cut in 0usize..2000) {
            let w = LE;
            let s = w.matrix(2, 0, &[1, 1], "s", &[w.small(MI_INT32, &2i32.to_le_bytes()), w.elem(MI_INT8, b"a\0"), w.double_vec("", &ramp(20))]);
            let mut f = w.file(&[w.double_vec("X1_DE_time", &ramp(30)), s, w.compressed(&w.double_vec("z", &ramp(40)))]);
            let p = pos % f.len();
            f[p] = val;
            let c = cut.min(f.len());
            let _ = parse_variables(&f[..c]);
            if let Ok(vars) = parse_variables(&f) {
                let _ = to_recording(Path::new("1.mat"), &vars);
            }
        }
    }
}
