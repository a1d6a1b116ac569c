//! Reading tensors out of safetensors and .npy files, with errors that name the file and the
//! tensor. f16 and i32 are converted to what the engine computes with (f32, i64).

use std::collections::HashMap;
use std::path::Path;

use safetensors::{Dtype, SafeTensors};

use crate::error::{Error, Result};

/// A host tensor read from a file.
#[derive(Debug, Clone, PartialEq)]
pub struct HostTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// A whole safetensors file: its metadata and tensors, as f32 (or raw i32 for integer tensors).
pub struct TensorFile {
    pub path: String,
    pub metadata: HashMap<String, String>,
    tensors: HashMap<String, (Dtype, Vec<usize>, Vec<u8>)>,
}

pub(crate) fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let frac = (h & 0x3ff) as u32;
    let bits = match exp {
        0 if frac == 0 => sign,
        0 => {
            // Subnormal: normalise the fraction.
            let mut e = 127 - 15 + 1;
            let mut f = frac;
            while f & 0x400 == 0 {
                f <<= 1;
                e -= 1;
            }
            sign | (e << 23) | ((f & 0x3ff) << 13)
        }
        0x1f => sign | 0x7f80_0000 | (frac << 13),
        _ => sign | ((exp + 127 - 15) << 23) | (frac << 13),
    };
    f32::from_bits(bits)
}

/// The largest safetensors header read: the tensors' entries (a few kilobytes) and the
/// metadata, which is at most `config::MAX_METADATA_BYTES`.
pub const MAX_HEADER_BYTES: usize = crate::config::MAX_METADATA_BYTES + (2 << 20);

impl TensorFile {
    pub fn open(path: &Path) -> Result<TensorFile> {
        let shown = path.display().to_string();
        Self::from_bytes(&shown, &crate::io::read::read_file(path)?)
    }

    pub fn from_bytes(path: &str, bytes: &[u8]) -> Result<TensorFile> {
        let corrupt = |e: safetensors::SafeTensorError| {
            Error::file(
                path,
                format!("not a valid safetensors file (truncated or corrupt?): {e}"),
            )
        };
        // The header is parsed whole, its metadata strings with it: one far larger than any
        // weights file's is refused before that parse allocates several times its size.
        if let Some(n) = bytes
            .get(..8)
            .map(|b| u64::from_le_bytes(b.try_into().expect("8 bytes")))
        {
            // One past the file's end is the crate's to refuse as truncated or corrupt.
            if n > MAX_HEADER_BYTES as u64 && n <= bytes.len() as u64 {
                return Err(Error::file(
                    path,
                    format!(
                        "a safetensors header of {} MiB, more than any weights file's (at most {} MiB)",
                        n >> 20,
                        MAX_HEADER_BYTES >> 20
                    ),
                ));
            }
        }
        let (header_len, meta) = SafeTensors::read_metadata(bytes).map_err(corrupt)?;
        // The crate reads the header as a map, so a tensor (or metadata entry) listed twice
        // would load as whichever came last. The header is valid UTF-8 JSON by now.
        let header = std::str::from_utf8(&bytes[8..8 + header_len])
            .map_err(|e| Error::file(path, format!("not a valid safetensors file: {e}")))?;
        if let Some(twice) = crate::io::json::duplicate_key(header) {
            return Err(Error::file(
                path,
                format!("not a valid safetensors file: in its header, {twice}"),
            ));
        }
        let st = SafeTensors::deserialize(bytes).map_err(corrupt)?;
        let mut tensors = HashMap::new();
        for (name, view) in st.iter() {
            tensors.insert(
                name.to_string(),
                (view.dtype(), view.shape().to_vec(), view.data().to_vec()),
            );
        }
        Ok(TensorFile {
            path: path.to_string(),
            metadata: meta.metadata().clone().unwrap_or_default(),
            tensors,
        })
    }

    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(|s| s.as_str())
    }

    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }

    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|(_, s, _)| s.as_slice())
    }

    fn raw(&self, name: &str) -> Result<&(Dtype, Vec<usize>, Vec<u8>)> {
        self.tensors
            .get(name)
            .ok_or_else(|| Error::file(&self.path, format!("tensor '{name}' is missing")))
    }

    /// A float tensor (f32, f16 or bf16) as f32; NaN or infinity is an error.
    pub fn f32(&self, name: &str) -> Result<HostTensor> {
        let (dtype, shape, bytes) = self.raw(name)?;
        let data: Vec<f32> = match dtype {
            Dtype::F32 => bytes
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
            Dtype::F16 => bytes
                .chunks_exact(2)
                .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
                .collect(),
            Dtype::BF16 => bytes
                .chunks_exact(2)
                .map(|c| f32::from_bits((u16::from_le_bytes([c[0], c[1]]) as u32) << 16))
                .collect(),
            other => {
                let read = "float tensors are read as F32, F16 or BF16";
                return Err(Error::file(
                    &self.path,
                    format!("tensor '{name}' is {other:?}; {read}"),
                ));
            }
        };
        if let Some(i) = data.iter().position(|v| !v.is_finite()) {
            return Err(Error::file(
                &self.path,
                format!(
                    "tensor '{name}' has a non-finite value ({}) at element {i}",
                    data[i]
                ),
            ));
        }
        Ok(HostTensor {
            shape: shape.clone(),
            data,
        })
    }

    /// An integer tensor (i32 or i64) as i64.
    pub fn i64(&self, name: &str) -> Result<(Vec<usize>, Vec<i64>)> {
        let (dtype, shape, bytes) = self.raw(name)?;
        let data = match dtype {
            Dtype::I32 => bytes
                .chunks_exact(4)
                .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as i64)
                .collect(),
            Dtype::I64 => bytes
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes(c.try_into().unwrap()))
                .collect(),
            other => {
                return Err(Error::file(
                    &self.path,
                    format!("tensor '{name}' is {other:?}, expected i32 or i64"),
                ))
            }
        };
        Ok((shape.clone(), data))
    }

    /// Is the tensor stored as f32 exactly (weights must be).
    pub fn is_f32(&self, name: &str) -> bool {
        matches!(self.tensors.get(name), Some((Dtype::F32, _, _)))
    }
}

/// How a `.npy` file begins.
pub const NPY_MAGIC: &[u8] = b"\x93NUMPY";

/// A little-endian float array from a `.npy` file (`<f4` or `<f2`, C order).
pub fn read_npy(path: &Path) -> Result<HostTensor> {
    npy_from_bytes(
        &path.display().to_string(),
        &crate::io::read::read_file(path)?,
    )
}

/// [`read_npy`] on bytes already read; `shown` names the file.
pub fn npy_from_bytes(shown: &str, bytes: &[u8]) -> Result<HostTensor> {
    let bad = |m: &str| Error::file(shown, format!("not a supported .npy file: {m}"));
    if bytes.len() < 10 || !bytes.starts_with(NPY_MAGIC) {
        return Err(bad("missing the NUMPY magic"));
    }
    let (header_len, start): (usize, usize) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => return Err(bad("unknown version")),
    };
    let header = start
        .checked_add(header_len)
        .and_then(|end| bytes.get(start..end))
        .ok_or_else(|| bad("truncated header"))?;
    let header = String::from_utf8_lossy(header);
    let field = |key: &str| npy_field(&header, key).ok_or_else(|| bad(&format!("no '{key}'")));
    let descr = match unquote(field("descr")?) {
        Some("<f4") => 4,
        Some("<f2") => 2,
        _ => return Err(bad("dtype must be little-endian float32 or float16")),
    };
    match field("fortran_order")? {
        "False" => {}
        "True" => return Err(bad("Fortran order is not supported")),
        other => {
            return Err(bad(&format!(
                "fortran_order '{}'",
                crate::error::shown(other)
            )))
        }
    }
    let shape: Vec<usize> = field("shape")?
        .strip_prefix('(')
        .and_then(|s| s.strip_suffix(')'))
        .ok_or_else(|| bad("bad shape"))?
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse().map_err(|_| bad("bad shape")))
        .collect::<Result<_>>()?;
    let n = shape
        .iter()
        .try_fold(descr, |acc: usize, &d| acc.checked_mul(d))
        .ok_or_else(|| bad("shape too large"))?
        / descr;
    let body = &bytes[start + header_len..];
    if body.len() != n * descr {
        return Err(Error::file(
            shown,
            format!(
                "shape {shape:?} needs {} bytes of data, the file has {} (truncated?)",
                n * descr,
                body.len()
            ),
        ));
    }
    let data: Vec<f32> = if descr == 4 {
        body.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    } else {
        body.chunks_exact(2)
            .map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]])))
            .collect()
    };
    if let Some(i) = data.iter().position(|v| !v.is_finite()) {
        return Err(Error::file(
            shown,
            format!("non-finite value at element {i}"),
        ));
    }
    Ok(HostTensor { shape, data })
}

/// The value of `key` in a `.npy` header, a Python dict literal such as `{'descr': '<f4',
/// 'fortran_order': False, 'shape': (3, 4), }`: the text after the key's colon up to the next
/// comma outside parentheses, trimmed. Keys may be in either quote, as Python writes either.
fn npy_field<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = [format!("'{key}'"), format!("\"{key}\"")]
        .iter()
        .find_map(|k| header.find(k.as_str()).map(|i| i + k.len()))?;
    let rest = header[at..].trim_start().strip_prefix(':')?;
    let mut depth = 0usize;
    let end = rest
        .char_indices()
        .find(|&(_, c)| match c {
            '(' => {
                depth += 1;
                false
            }
            ')' => {
                depth = depth.saturating_sub(1);
                false
            }
            ',' | '}' => depth == 0,
            _ => false,
        })
        .map_or(rest.len(), |(i, _)| i);
    Some(rest[..end].trim())
}

/// A Python string literal's contents, in either quote.
fn unquote(v: &str) -> Option<&str> {
    ['\'', '"']
        .iter()
        .find_map(|q| v.strip_prefix(*q)?.strip_suffix(*q))
}

#[cfg(test)]
mod tests {
    use super::{f16_to_f32, npy_field, unquote, TensorFile};

    /// A safetensors file of `header` and four bytes of data.
    fn file(header: &str) -> Vec<u8> {
        let mut b = (header.len() as u64).to_le_bytes().to_vec();
        b.extend(header.as_bytes());
        b.extend(1f32.to_le_bytes());
        b
    }

    #[test]
    fn a_tensor_listed_twice_is_refused() {
        let entry = |dtype| format!(r#"{{"dtype":"{dtype}","shape":[1],"data_offsets":[0,4]}}"#);
        let once = format!(r#"{{"a":{}}}"#, entry("F32"));
        assert!(TensorFile::from_bytes("x.safetensors", &file(&once)).is_ok());
        // The crate would keep the last, an I32 here.
        let twice = format!(r#"{{"a":{},"a":{}}}"#, entry("F32"), entry("I32"));
        let e = TensorFile::from_bytes("x.safetensors", &file(&twice))
            .err()
            .expect("refused")
            .to_string();
        let want =
            "x.safetensors: not a valid safetensors file: in its header, key 'a' is given twice";
        assert!(e.starts_with(want), "{e}");
    }

    #[test]
    fn a_tensor_of_a_type_the_engine_does_not_read_names_the_types_it_does() {
        let h = r#"{"a":{"dtype":"F64","shape":[],"data_offsets":[0,8]}}"#;
        let mut b = file(h);
        b.extend([0u8; 4]);
        let file = TensorFile::from_bytes("x.safetensors", &b).unwrap();
        assert_eq!(
            file.f32("a").unwrap_err().to_string(),
            "x.safetensors: tensor 'a' is F64; float tensors are read as F32, F16 or BF16"
        );
    }

    #[test]
    fn npy_header_fields_in_either_quote_and_spacing() {
        let h = "{'descr': '<f4', 'fortran_order':True, \"shape\" : (3, 4), 'x': '<f2'}";
        assert_eq!(npy_field(h, "descr").and_then(unquote), Some("<f4"));
        assert_eq!(npy_field(h, "fortran_order"), Some("True"));
        assert_eq!(npy_field(h, "shape"), Some("(3, 4)"));
        assert_eq!(npy_field("{'shape': (5,), }", "shape"), Some("(5,)"));
        assert_eq!(npy_field(h, "missing"), None);
        assert_eq!(unquote("\"<f2\""), Some("<f2"));
    }

    #[test]
    fn f16_conversion() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x3555), 0.333_251_95);
        assert_eq!(f16_to_f32(0x0001), 5.960_464_5e-8); // smallest subnormal
        assert!(f16_to_f32(0x7c00).is_infinite());
    }
}
