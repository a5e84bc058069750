//! Composite fields as the heads emit them in eval mode, read from `.npz` archives.
//!
//! CIF: `(n_keypoints, 5, H, W)` = `[b, c, x, y, s]`; CAF: `(n_connections, 8, H, W)` =
//! `[b, c, x1, y1, x2, y2, s1, s2]`; positions and scales in field cells (multiply by the head
//! stride for input pixels). [`FieldLayout`] knows the component offsets.

use std::fs::File;
use std::io::{Cursor, Read};
use std::ops::Range;
use std::path::Path;

use ndarray::{Array4, ArrayView4};
use ndarray_npy::ReadNpyExt;
use ndarray_npy::npy::header::Header;

use crate::headmeta::FieldLayout;
use crate::limits::MAX_ARRAY_BYTES;
use crate::{Error, Result};

/// Chunks of 16 confidences (cache lines) in a block of [`FieldView::active_cells`]' scan,
/// fetched while the block before is scanned.
const FETCH_AHEAD: usize = 32;

/// Writes `float32` arrays to an uncompressed `.npz` archive (as `numpy.savez`), e.g. the
/// head outputs `head0`, `head1`, ... of `pifpaf fields`.
pub fn write_npz(path: &Path, arrays: &[(&str, ndarray::ArrayViewD<'_, f32>)]) -> Result<()> {
    let fail = |reason: String| Error::Npz { path: path.to_owned(), reason };
    let file = File::create(path).map_err(|e| Error::io(path, e))?;
    let mut npz = ndarray_npy::NpzWriter::new(file);
    for (name, array) in arrays {
        npz.add_array(*name, array).map_err(|e| fail(format!("array `{name}`: {e}")))?;
    }
    npz.finish().map_err(|e| fail(e.to_string()))?;
    Ok(())
}

/// Reads the named 4-d `float32` arrays from an `.npz` archive.
///
/// Each entry's `.npy` header is read first and no more data is decompressed than it declares
/// (at most [`MAX_ARRAY_BYTES`]), so a truncated archive, a lying header or a zip bomb is an
/// error naming the file and the array, with memory bounded by the declared array.
pub fn read_npz(path: &Path, names: &[&str]) -> Result<Vec<Array4<f32>>> {
    let npz_error = |array: &str, reason: String| Error::Npz {
        path: path.to_owned(),
        reason: format!("array `{array}`: {reason}"),
    };
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut archive = zip::ZipArchive::new(file)
        .map_err(|e| Error::Npz { path: path.to_owned(), reason: format!("not an .npz (zip) archive: {e}") })?;
    names
        .iter()
        .map(|&name| {
            let entry_name = format!("{name}.npy");
            let entry = match archive.index_for_name(&entry_name).or_else(|| archive.index_for_name(name)) {
                Some(index) => archive.by_index(index),
                None => {
                    let present: Vec<String> =
                        archive.file_names().filter_map(|n| n.ok()).map(|n| n.to_string()).collect();
                    return Err(npz_error(name, format!("not in the archive (it holds {})", present.join(", "))));
                }
            };
            let entry = entry.map_err(|e| npz_error(name, e.to_string()))?;
            read_npy_from(entry).map_err(|reason| npz_error(name, reason))
        })
        .collect()
}

/// The fields files of a sequence folder in frame order: `frame0/fields.npz`,
/// `frame1/fields.npz`, ... (the layout of the tracking fixtures and of `pifpaf
/// decode-tracking`); an error names a folder without frames or the first frame missing.
pub fn sequence_frames(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut frames: Vec<usize> = Vec::new();
    for entry in entries {
        let name = entry.map_err(|e| Error::io(dir, e))?.file_name();
        if let Some(n) = name.to_str().and_then(|n| n.strip_prefix("frame")).and_then(|n| n.parse().ok()) {
            frames.push(n);
        }
    }
    frames.sort_unstable();
    if frames.is_empty() {
        return Err(Error::invalid(dir.display().to_string(), "no frame0/, frame1/, ... folders inside"));
    }
    if let Some(twice) = frames.windows(2).find(|w| w[0] == w[1]) {
        return Err(Error::invalid(dir.display().to_string(), format!("two folders for frame {}", twice[0])));
    }
    if let Some(missing) = (0..).zip(&frames).find(|(i, n)| i != *n).map(|(i, _)| i) {
        return Err(Error::invalid(dir.display().to_string(), format!("frame{missing}/ is missing")));
    }
    Ok(frames.iter().map(|n| dir.join(format!("frame{n}")).join("fields.npz")).collect())
}

/// Reads a 4-d `float32` `.npy` file (e.g. a network input `(1, 3, H, W)`) with the guards of
/// [`read_npz`].
pub fn read_npy(path: &Path) -> Result<Array4<f32>> {
    let fail = |reason: String| Error::Npz { path: path.to_owned(), reason };
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    read_npy_from(std::io::BufReader::new(file)).map_err(fail)
}

/// Reads one 4-d `float32` `.npy` document from `reader`: its header first, then exactly the
/// data the header's shape declares (refused above [`MAX_ARRAY_BYTES`]), so that neither a
/// lying header nor a stream that inflates without end allocates more than the declared array.
fn read_npy_from(mut reader: impl Read) -> std::result::Result<Array4<f32>, String> {
    let header = Header::from_reader(&mut reader).map_err(|e| format!("bad .npy header: {e}"))?;
    if header.shape.len() != 4 {
        return Err(format!("expected 4 dimensions, got shape {:?}", header.shape));
    }
    let data_len = header.shape.iter().try_fold(4u64, |n, &d| n.checked_mul(d as u64));
    let data_len = data_len
        .filter(|&n| n <= MAX_ARRAY_BYTES)
        .ok_or_else(|| format!("shape {:?} is larger than {MAX_ARRAY_BYTES} bytes of float32 data", header.shape))?;
    let mut bytes = header.to_bytes().map_err(|e| format!("bad .npy header: {e}"))?;
    let header_len = bytes.len() as u64;
    reader.take(data_len + 1).read_to_end(&mut bytes).map_err(|e| format!("cannot read the data: {e}"))?;
    match bytes.len() as u64 - header_len {
        read if read < data_len => {
            Err(format!("shape {:?} does not fit the {read} bytes of float32 data", header.shape))
        }
        read if read > data_len => Err(format!("more data than the shape {:?} holds", header.shape)),
        _ => Array4::<f32>::read_npy(Cursor::new(bytes)).map_err(|e| format!("{e} (float32 expected)")),
    }
}

/// Checks that `field` has the shape of `layout`: `(n_fields, n_components, H, W)`.
pub fn check_shape(field: &ArrayView4<'_, f32>, layout: &FieldLayout, what: &str) -> Result<()> {
    let shape = field.shape();
    if shape[0] != layout.n_fields || shape[1] != layout.n_components() {
        return Err(Error::Shape {
            what: what.to_owned(),
            expected: format!("({}, {}, H, W)", layout.n_fields, layout.n_components()),
            got: shape.to_vec(),
        });
    }
    Ok(())
}

/// A composite field in standard layout, `(n_fields, n_components, H, W)` as one slice, with
/// its [`FieldLayout`]: what the decoder reads.
#[derive(Debug, Clone, Copy)]
pub struct FieldView<'a> {
    data: &'a [f32],
    layout: FieldLayout,
    height: usize,
    width: usize,
    what: &'a str,
}

impl<'a> FieldView<'a> {
    /// A view of `field` (which must be in standard layout) after checking its shape against
    /// `layout`; `what` names the head in errors.
    pub fn new(field: ArrayView4<'a, f32>, layout: FieldLayout, what: &'a str) -> Result<Self> {
        check_shape(&field, &layout, what)?;
        let data = field.to_slice().ok_or_else(|| Error::invalid(what, "field is not in standard (C) layout"))?;
        Ok(Self { data, layout, height: field.shape()[2], width: field.shape()[3], what })
    }

    /// The field layout.
    pub fn layout(&self) -> FieldLayout {
        self.layout
    }

    /// `(H, W)`.
    pub fn dim(&self) -> (usize, usize) {
        (self.height, self.width)
    }

    /// The `H * W` values of `component` of field `f`, row-major.
    pub fn plane(&self, f: usize, component: usize) -> &'a [f32] {
        let n = self.height * self.width;
        let start = (f * self.layout.n_components() + component) * n;
        &self.data[start..start + n]
    }

    /// The row-major indices of the cells of field `f` whose confidence reaches `threshold`,
    /// after checking that the values read there are finite: all confidences, and at those
    /// cells the confidences and the `read` components (a value read only at some of them is
    /// checked there, by [`FieldView::value_at`]).
    pub fn active_cells(&self, f: usize, threshold: f32, read: Range<usize>) -> Result<Vec<u32>> {
        let confidence = self.plane(f, self.layout.confidence(0));
        // Most cells are below threshold: a branch-free test of each chunk of 16 cells, which
        // the compiler keeps in SIMD registers, skips them. It compares the bits of |c| with
        // those of the (non-negative) threshold, which for floats orders like the values and
        // puts NaN and infinity above every threshold; a chunk with such a cell is looked at
        // cell by cell.
        let threshold_bits = threshold.max(0.0).to_bits();
        let flag = |c: f32| (c.to_bits() & 0x7fff_ffff) >= threshold_bits;
        let mut active = Vec::with_capacity(256);
        let mut non_finite = false;
        // The cells of a chunk at or above threshold, as bits, and whether one is not finite:
        // on a fixed-size chunk, in compares the compiler vectorizes.
        let mut visit = |offset: usize, chunk: &[f32; 16], n: usize| {
            let mut hits = 0u16;
            for (k, &c) in chunk.iter().enumerate() {
                hits |= u16::from(c >= threshold) << k;
            }
            non_finite |= chunk.iter().fold(false, |bad, c| bad | !c.is_finite());
            let mut hits = u32::from(hits) & ((1u32 << n) - 1);
            if hits != 0 {
                // the components read at these cells, checked below, on their way meanwhile
                for component in read.clone() {
                    crate::cache::fetch(&self.plane(f, component)[offset..offset + n]);
                }
            }
            while hits != 0 {
                active.push(offset as u32 + hits.trailing_zeros());
                hits &= hits - 1;
            }
        };
        let (chunks, tail) = confidence.as_chunks::<16>();
        // The plane comes from memory: its next block is fetched while one block is scanned
        // (a plane spans pages, where the hardware's prefetchers stop).
        let fetch_block = |block: usize| {
            let start = (block * FETCH_AHEAD * 16).min(confidence.len());
            crate::cache::fetch(&confidence[start..(start + FETCH_AHEAD * 16).min(confidence.len())]);
        };
        fetch_block(0);
        for (block, chunks) in chunks.chunks(FETCH_AHEAD).enumerate() {
            fetch_block(block + 1);
            for (index, chunk) in chunks.iter().enumerate() {
                if chunk.iter().fold(false, |hit, &c| hit | flag(c)) {
                    visit((block * FETCH_AHEAD + index) * 16, chunk, 16);
                }
            }
        }
        let mut last = [0.0; 16];
        last[..tail.len()].copy_from_slice(tail);
        visit(confidence.len() - tail.len(), &last, tail.len());
        if non_finite {
            let cell = confidence.iter().position(|c| !c.is_finite()).unwrap_or(0);
            return Err(self.non_finite(f, self.layout.confidence(0), cell));
        }
        for component in read {
            let plane = self.plane(f, component);
            if let Some(&cell) = active.iter().find(|&&cell| !plane[cell as usize].is_finite()) {
                return Err(self.non_finite(f, component, cell as usize));
            }
        }
        Ok(active)
    }

    /// `component` of field `f` at the row-major `cell`, an error if it is not finite.
    pub fn value_at(&self, f: usize, component: usize, cell: usize) -> Result<f32> {
        let value = self.plane(f, component)[cell];
        if value.is_finite() { Ok(value) } else { Err(self.non_finite(f, component, cell)) }
    }

    fn non_finite(&self, f: usize, component: usize, cell: usize) -> Error {
        Error::NonFinite {
            what: self.what.to_owned(),
            value: self.plane(f, component)[cell],
            index: vec![f, component, cell / self.width, cell % self.width],
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::Write;

    use super::*;

    fn fixture() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../../shared/reference/fixtures/decoder/val-clean/139/fields.npz")
    }

    #[test]
    fn reads_the_reference_fields() {
        let arrays = read_npz(&fixture(), &["cif", "caf"]).unwrap();
        assert_eq!(&arrays[0].shape()[..2], &[17, 5]);
        assert_eq!(&arrays[1].shape()[..2], &[19, 8]);
        assert_eq!(arrays[0].shape()[2..], arrays[1].shape()[2..]);
        check_shape(&arrays[0].view(), &FieldLayout::cif(17), "cif").unwrap();
        check_shape(&arrays[1].view(), &FieldLayout::caf(19), "caf").unwrap();
        let err = check_shape(&arrays[1].view(), &FieldLayout::caf(44), "caf").unwrap_err().to_string();
        assert!(err.contains("(44, 8, H, W)"), "{err}");
    }

    #[test]
    fn truncated_and_foreign_archives_are_errors() {
        let bytes = std::fs::read(fixture()).unwrap();
        let tmp = tempfile::Builder::new().prefix("pifpaf-fields-").tempdir().unwrap();
        let dir = tmp.path();
        for (name, content) in [("truncated.npz", &bytes[..bytes.len() / 2]), ("text.npz", b"not a zip".as_slice())] {
            let path = dir.join(name);
            std::fs::write(&path, content).unwrap();
            let err = read_npz(&path, &["cif"]).unwrap_err().to_string();
            assert!(err.contains(name), "{err}");
        }
        let err = read_npz(&fixture(), &["pif"]).unwrap_err().to_string();
        assert!(err.contains("cif.npy"), "names what the archive holds: {err}");
        assert!(read_npz(&dir.join("missing.npz"), &["cif"]).is_err());
    }

    #[test]
    fn corrupted_archives_never_panic() {
        let bytes = std::fs::read(fixture()).unwrap();
        let dir = tempfile::Builder::new().prefix("pifpaf-fields-flip-").tempdir().unwrap();
        let path = dir.path().join("flipped.npz");
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for _ in 0..200 {
            let mut corrupted = bytes.clone();
            for _ in 0..4 {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let at = (state % corrupted.len() as u64) as usize;
                corrupted[at] ^= (state >> 32) as u8 | 1;
            }
            std::fs::write(&path, &corrupted).unwrap();
            // an error or, where the flips hit no checked byte, arrays: never a panic
            if let Ok(arrays) = read_npz(&path, &["cif", "caf"]) {
                assert_eq!(arrays.len(), 2);
            }
        }
    }

    /// An `.npz` archive at `path` with one deflated member `cif.npy`: a header of `shape`,
    /// then `data`.
    fn write_member(path: &Path, shape: &str, data: &[u8]) {
        let mut zip = zip::ZipWriter::new(File::create(path).unwrap());
        let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
        zip.start_file("cif.npy", options).unwrap();
        let mut header = b"\x93NUMPY\x01\x00".to_vec();
        let mut dict = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape}, }}").into_bytes();
        while !(10 + dict.len() + 1).is_multiple_of(64) {
            dict.push(b' ');
        }
        dict.push(b'\n');
        header.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        header.extend_from_slice(&dict);
        zip.write_all(&header).unwrap();
        zip.write_all(data).unwrap();
        zip.finish().unwrap();
    }

    #[test]
    fn lying_headers_and_zip_bombs_allocate_nothing() {
        let dir = tempfile::Builder::new().prefix("pifpaf-fields-bomb-").tempdir().unwrap();
        let path = dir.path().join("huge.npz");
        write_member(&path, "(100000, 100000, 1000, 1000)", &[0; 64]);
        let err = read_npz(&path, &["cif"]).unwrap_err().to_string();
        assert!(err.contains("huge.npz") && err.contains("larger than 1073741824 bytes"), "{err}");
        write_member(&path, "(1, 1, 4, 4)", &[0; 60]);
        let err = read_npz(&path, &["cif"]).unwrap_err().to_string();
        assert!(err.contains("does not fit the 60 bytes"), "{err}");
        // 64 MiB of zeros behind a header of 64 bytes: refused after 65 are read
        write_member(&path, "(1, 1, 4, 4)", &vec![0; 64 << 20]);
        let err = read_npz(&path, &["cif"]).unwrap_err().to_string();
        assert!(err.contains("array `cif`: more data than the shape [1, 1, 4, 4] holds"), "{err}");
        write_member(&path, "(1, 1, 4, 4)", &[0; 64]);
        assert_eq!(read_npz(&path, &["cif"]).unwrap()[0].shape(), [1, 1, 4, 4]);
    }

    #[test]
    fn non_finite_values_are_found_where_read() {
        let mut cif = Array4::<f32>::zeros((2, 5, 3, 40));
        let layout = FieldLayout::cif(2);
        let active = |cif: &Array4<f32>, f| {
            FieldView::new(cif.view(), layout, "cif").unwrap().active_cells(f, 0.1, layout.regressions())
        };
        assert!(active(&cif, 1).unwrap().is_empty());
        // an unread cell may hold anything
        cif[[1, 2, 1, 1]] = f32::NAN;
        assert!(active(&cif, 1).unwrap().is_empty());
        cif[[1, 1, 1, 1]] = 0.5;
        cif[[1, 1, 2, 39]] = 0.1;
        let err = active(&cif, 1).unwrap_err().to_string();
        assert!(err.contains("[1, 2, 1, 1]"), "{err}");
        cif[[1, 2, 1, 1]] = 0.0;
        assert_eq!(active(&cif, 1).unwrap(), vec![41, 119]);
        cif[[0, 1, 2, 3]] = f32::INFINITY;
        let err = active(&cif, 0).unwrap_err().to_string();
        assert!(err.contains("inf") && err.contains("[0, 1, 2, 3]"), "{err}");
        // a component not named is not checked, until it is read
        cif[[1, 4, 2, 39]] = f32::NAN;
        let view = FieldView::new(cif.view(), layout, "cif").unwrap();
        assert_eq!(view.active_cells(1, 0.1, layout.vectors()).unwrap(), vec![41, 119]);
        assert_eq!(view.value_at(1, layout.scale(0), 41).unwrap(), 0.0);
        let err = view.value_at(1, layout.scale(0), 119).unwrap_err().to_string();
        assert!(err.contains("NaN") && err.contains("[1, 4, 2, 39]"), "{err}");
    }

    /// The cells found in blocks fetched ahead are those at or above the threshold, in order,
    /// across the blocks' and the chunks' edges and in the last, partial chunk.
    #[test]
    fn active_cells_are_every_cell_at_or_above_the_threshold() {
        let (h, w) = (81, 61);
        let layout = FieldLayout::cif(1);
        let mut cif = Array4::<f32>::zeros((1, 5, h, w));
        let mut state = 12345u32;
        for c in cif.index_axis_mut(ndarray::Axis(1), 1).iter_mut() {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            *c = (state >> 8) as f32 / (1u32 << 24) as f32;
        }
        // cells at the edges of chunks (16) and of fetched blocks (16 * FETCH_AHEAD), the last
        // cell exactly at the threshold
        let edges = [15, 16, 16 * FETCH_AHEAD - 1, 16 * FETCH_AHEAD, 2 * 16 * FETCH_AHEAD + 1, h * w - 1];
        for cell in edges {
            cif[[0, 1, cell / w, cell % w]] = 0.95;
        }
        cif[[0, 1, h - 1, w - 1]] = 0.9;
        let view = FieldView::new(cif.view(), layout, "cif").unwrap();
        let found = view.active_cells(0, 0.9, layout.regressions()).unwrap();
        let expected: Vec<u32> = view
            .plane(0, layout.confidence(0))
            .iter()
            .enumerate()
            .filter(|(_, c)| **c >= 0.9)
            .map(|(i, _)| i as u32)
            .collect();
        assert_eq!(found, expected);
        assert!(edges.iter().all(|&cell| found.contains(&(cell as u32))));
    }
}
