//! Atomic 8-bit grayscale PNG writing.

use super::RenderError;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

static TMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// Writes `gray` (`width x height`, row-major, top row first) as an 8-bit grayscale PNG.
///
/// Atomic: the image goes to a temporary file in the same folder, is synced, and is then renamed
/// over `path`, so readers never see a half-written file. On error the temporary file is removed.
pub fn write_png(
    path: impl AsRef<Path>,
    width: usize,
    height: usize,
    gray: &[u8],
) -> Result<(), RenderError> {
    let path = path.as_ref();
    let expected = width.saturating_mul(height);
    if width == 0
        || height == 0
        || gray.len() != expected
        || u32::try_from(width).is_err()
        || u32::try_from(height).is_err()
    {
        return Err(RenderError::BufferSize {
            width,
            height,
            expected,
            got: gray.len(),
        });
    }
    let Some(name) = path.file_name() else {
        return Err(RenderError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "path has no file name"),
        });
    };
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(
        ".{}.{}.tmp",
        std::process::id(),
        TMP_COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = path.with_file_name(tmp_name);
    let result = write_tmp(&tmp, path, width as u32, height as u32, gray).and_then(|()| {
        std::fs::rename(&tmp, path).map_err(|source| RenderError::Io {
            path: path.to_path_buf(),
            source,
        })
    });
    if result.is_err() {
        // Best effort: the error being reported is the first one.
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

fn write_tmp(
    tmp: &PathBuf,
    dest: &Path,
    width: u32,
    height: u32,
    gray: &[u8],
) -> Result<(), RenderError> {
    let io_err = |source| RenderError::Io {
        path: tmp.clone(),
        source,
    };
    let png_err = |source| RenderError::Png {
        path: dest.to_path_buf(),
        source,
    };
    let file = File::create(tmp).map_err(io_err)?;
    let mut buf = BufWriter::new(file);
    {
        let mut enc = png::Encoder::new(&mut buf, width, height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut writer = enc.write_header().map_err(png_err)?;
        writer.write_image_data(gray).map_err(png_err)?;
        writer.finish().map_err(png_err)?;
    }
    buf.flush().map_err(io_err)?;
    let file = buf.into_inner().map_err(|e| io_err(e.into_error()))?;
    file.sync_all().map_err(io_err)?;
    Ok(())
}
