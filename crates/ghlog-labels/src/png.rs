//! Label images as files: class ids as an 8-bit palette PNG, the pixel value the class id (what
//! `ghlog score`, `ghlog train` and VOC/CVAT-style tools read), the palette
//! ([`crate::palette::png_palette`]) only showing it.

/// `ids` (`width * height` class ids, row-major) as a palette PNG; `None` when `ids` does not
/// hold `width * height` values.
pub fn encode(width: u32, height: u32, ids: &[u8]) -> Option<Vec<u8>> {
    if ids.len() as u64 != u64::from(width) * u64::from(height) {
        return None;
    }
    let mut bytes = Vec::new();
    let mut enc = png::Encoder::new(&mut bytes, width, height);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(crate::palette::png_palette());
    let mut w = enc.write_header().ok()?;
    w.write_image_data(ids).ok()?;
    w.finish().ok()?;
    Some(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pixel_is_the_class_id_and_the_palette_ghlogs() {
        let ids = [0, 1, 2, crate::IGNORE, 6, 7];
        let bytes = encode(3, 2, &ids).expect("encodes");
        let mut reader = png::Decoder::new(std::io::Cursor::new(&bytes))
            .read_info()
            .expect("a PNG");
        assert_eq!(reader.info().color_type, png::ColorType::Indexed);
        assert_eq!(
            reader.info().palette.as_deref(),
            Some(&crate::palette::png_palette()[..])
        );
        let mut buf = vec![0; reader.output_buffer_size().expect("sized")];
        let info = reader.next_frame(&mut buf).expect("a frame");
        let rows: Vec<u8> = (0..2)
            .flat_map(|y| buf[y * info.line_size..y * info.line_size + 3].to_vec())
            .collect();
        assert_eq!(rows, ids);
        assert!(encode(3, 3, &ids).is_none());
    }
}
