//! Helpers shared by the tests: tiny PNGs in a private temporary directory.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A private temporary directory, removed on drop.
pub struct TempDir(pub PathBuf);

impl TempDir {
    pub fn new(name: &str) -> Self {
        let dir =
            std::env::temp_dir().join(format!("sono-imaging-test-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Self(dir)
    }

    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The grey value of pixel (x, y) of test picture `index`.
pub fn pixel(index: usize, x: u32, y: u32) -> u8 {
    (index as u32 * 40 + y * 8 + x) as u8
}

/// Writes `NAME` as a `width` x `height` grey PNG of picture `index`.
pub fn write_png(dir: &Path, name: &str, index: usize, width: u32, height: u32) -> PathBuf {
    let img = image::GrayImage::from_fn(width, height, |x, y| image::Luma([pixel(index, x, y)]));
    let path = dir.join(name);
    img.save(&path).unwrap();
    path
}

/// Writes `count` 8x6 pictures named so that name order is index order.
pub fn write_pngs(dir: &Path, count: usize) {
    for i in 0..count {
        write_png(dir, &format!("img-{i:03}.png"), i, 8, 6);
    }
}

/// Picture `index` cropped to `[x, y, w, h]`, row-major.
pub fn expected(index: usize, [x, y, w, h]: [u32; 4]) -> Vec<u8> {
    let mut out = Vec::new();
    for row in y..y + h {
        for col in x..x + w {
            out.push(pixel(index, col, row));
        }
    }
    out
}
