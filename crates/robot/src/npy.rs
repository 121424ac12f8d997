//! Minimal `.npy` (NumPy format 1.0/2.0/3.0) reading and writing of 2-D little-endian float arrays,
//! C order, for `--example act`.

use std::path::Path;

/// A `.npy` failure.
#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    /// Read or write failed.
    #[error("{path}: {source}")]
    Io {
        /// Path.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// The file is not a supported `.npy`.
    #[error("{path}: {message}")]
    Format {
        /// Path.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// Reads a 2-D `<f4` or `<f8` array (C order) as f32: (data, rows, cols).
pub fn read_f32_2d(path: &Path) -> Result<(Vec<f32>, usize, usize), NpyError> {
    let ps = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| NpyError::Io {
        path: ps.clone(),
        source,
    })?;
    let bad = |m: &str| NpyError::Format {
        path: ps.clone(),
        message: m.into(),
    };
    let Some((b"\x93NUMPY", &[major, _, l0, l1, ..])) = bytes.split_at_checked(6) else {
        return Err(bad("not a .npy file (magic)"));
    };
    let (hlen, start) = match major {
        1 => (u16::from_le_bytes([l0, l1]) as usize, 10),
        2 | 3 => {
            let Some(&[l2, l3]) = bytes.get(10..12) else {
                return Err(bad("truncated header"));
            };
            (u32::from_le_bytes([l0, l1, l2, l3]) as usize, 12)
        }
        v => return Err(bad(&format!("unsupported .npy version {v}"))),
    };
    let header = bytes
        .get(start..start + hlen)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| bad("truncated or non-UTF-8 header"))?;
    let field = |key: &str| -> Option<&str> {
        let i = header.find(&format!("'{key}'"))?;
        let rest = header.get(i + key.len() + 2..)?;
        let rest = rest.trim_start().strip_prefix(':')?.trim_start();
        Some(rest)
    };
    let descr = field("descr").ok_or_else(|| bad("no descr"))?;
    let width = if descr.starts_with("'<f4'") {
        4
    } else if descr.starts_with("'<f8'") {
        8
    } else {
        return Err(bad(&format!(
            "dtype {} (expected '<f4' or '<f8')",
            descr.split(',').next().unwrap_or("")
        )));
    };
    let fortran = field("fortran_order").ok_or_else(|| bad("no fortran_order"))?;
    if !fortran.starts_with("False") {
        return Err(bad("Fortran-order arrays are not supported"));
    }
    let shape = field("shape").ok_or_else(|| bad("no shape"))?;
    let inner = shape
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| bad("malformed shape"))?;
    let dims: Vec<usize> = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse().map_err(|_| bad("malformed shape")))
        .collect::<Result<_, _>>()?;
    let (rows, cols) = match dims.as_slice() {
        [r, c] => (*r, *c),
        [c] => (1, *c),
        _ => return Err(bad(&format!("shape {dims:?} is not 2-D"))),
    };
    let data = bytes.get(start + hlen..).unwrap_or_default();
    let n = rows * cols;
    if data.len() != n * width {
        return Err(bad(&format!(
            "{} data bytes for shape ({rows}, {cols}) of {width}-byte floats",
            data.len()
        )));
    }
    let v = if width == 4 {
        let (words, _) = data.as_chunks::<4>();
        words.iter().map(|&c| f32::from_le_bytes(c)).collect()
    } else {
        let (words, _) = data.as_chunks::<8>();
        words
            .iter()
            .map(|&c| f64::from_le_bytes(c) as f32)
            .collect()
    };
    Ok((v, rows, cols))
}

/// Writes a 2-D `<f4` array (C order), atomically (temp file, then rename).
pub fn write_f32_2d(path: &Path, data: &[f32], rows: usize, cols: usize) -> Result<(), NpyError> {
    let ps = path.display().to_string();
    if data.len() != rows * cols {
        return Err(NpyError::Format {
            path: ps,
            message: format!("{} values for shape ({rows}, {cols})", data.len()),
        });
    }
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    let total = 10 + header.len() + 1;
    header.push_str(&" ".repeat((64 - total % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(b"\x93NUMPY\x01\x00");
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let tmp = path.with_extension("npy.tmp");
    std::fs::write(&tmp, &out)
        .and_then(|()| std::fs::rename(&tmp, path))
        .map_err(|source| NpyError::Io { path: ps, source })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roundtrip_and_errors() {
        let dir = std::env::temp_dir().join(format!("vlpr-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.npy");
        let v: Vec<f32> = (0..12).map(|i| i as f32 * 0.5).collect();
        write_f32_2d(&p, &v, 3, 4).unwrap();
        let (r, n, m) = read_f32_2d(&p).unwrap();
        assert_eq!((n, m), (3, 4));
        assert_eq!(r, v);
        std::fs::write(&p, b"nope").unwrap();
        assert!(matches!(read_f32_2d(&p), Err(NpyError::Format { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
