//! The built-in 5 x 7 bitmap font: glyphs for digits, A-Z and a little punctuation, and
//! [`Image`]'s text drawing and measuring.

use super::raster::Image;

impl Image {
    /// Writes `text` with the built-in 5 x 7 font, each font pixel `scale` x `scale` image
    /// pixels, top-left corner at `(x, y)`; returns the width drawn, as [`Image::text_width`].
    /// Covers digits, A-Z (lower case is drawn as upper case), space and `. - : / , ( ) % + =`;
    /// any other character leaves a blank.
    pub fn text(&mut self, x: i64, y: i64, text: &str, scale: usize, colour: [u8; 3]) -> usize {
        let s = scale.max(1) as i64;
        let mut cx = x;
        for ch in text.chars() {
            if let Some(rows) = glyph(ch) {
                for (ry, bits) in rows.iter().enumerate() {
                    for rx in 0..5i64 {
                        if (bits >> (4 - rx)) & 1 == 1 {
                            self.fill_rect(cx + rx * s, y + ry as i64 * s, s, s, colour, 1.0);
                        }
                    }
                }
            }
            cx += 6 * s;
        }
        Image::text_width(text, scale)
    }

    /// Width in pixels of `text` drawn at `scale` (glyphs are 5 wide with a 1-pixel gap).
    pub fn text_width(text: &str, scale: usize) -> usize {
        let n = text.chars().count();
        if n == 0 {
            0
        } else {
            (6 * n - 1) * scale.max(1)
        }
    }

    /// Height in pixels of a line of text at `scale`.
    pub fn text_height(scale: usize) -> usize {
        7 * scale.max(1)
    }
}

/// The 5 x 7 glyph of `ch`: seven rows, bit 4 the leftmost column.
fn glyph(ch: char) -> Option<[u8; 7]> {
    Some(match ch.to_ascii_uppercase() {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        'A' => [0x0E, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'B' => [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E],
        'C' => [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E],
        'D' => [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C],
        'E' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F],
        'F' => [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10],
        'G' => [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F],
        'H' => [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11],
        'I' => [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'J' => [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C],
        'K' => [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11],
        'L' => [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F],
        'M' => [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11],
        'N' => [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11],
        'O' => [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'P' => [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10],
        'Q' => [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D],
        'R' => [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'T' => [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04],
        'U' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E],
        'V' => [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'W' => [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A],
        'X' => [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11],
        'Y' => [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04],
        'Z' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F],
        ' ' => [0; 7],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0x01, 0x01, 0x02, 0x04, 0x08, 0x10, 0x10],
        ',' => [0, 0, 0, 0, 0x0C, 0x04, 0x08],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '+' => [0, 0x04, 0x04, 0x1F, 0x04, 0x04, 0],
        '=' => [0, 0, 0x1F, 0, 0x1F, 0, 0],
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::palette::WHITE;

    #[test]
    fn text_draws_pixels_inside_its_box() {
        let mut img = Image::new(80, 20, [0, 0, 0]);
        let w = img.text(2, 3, "D10 seed 23/5.", 1, WHITE);
        assert_eq!(w, Image::text_width("D10 seed 23/5.", 1));
        assert_eq!(w, 14 * 6 - 1);
        let lit_px: Vec<(usize, usize)> = (0..20)
            .flat_map(|y| (0..80).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get(x, y) == WHITE)
            .collect();
        assert!(lit_px.len() > 50, "{} pixels", lit_px.len());
        assert!(
            lit_px
                .iter()
                .all(|&(x, y)| (2..2 + w).contains(&x) && (3..10).contains(&y))
        );
        // Scale 2 doubles the box; a blank or unknown character draws nothing.
        let mut big = Image::new(40, 20, [0, 0, 0]);
        assert_eq!(big.text(0, 0, "8", 2, WHITE), 10);
        // '8' starts one font pixel in (columns 2..4 at scale 2), its left stroke one row down.
        assert_eq!(big.get(2, 0), WHITE);
        assert_eq!(big.get(1, 0), [0, 0, 0]);
        assert_eq!(big.get(0, 2), WHITE);
        let mut blank = Image::new(40, 20, [0, 0, 0]);
        blank.text(0, 0, " ~", 2, WHITE);
        assert!(blank.rgb.iter().all(|&v| v == 0));
        // Every character the titles use has a glyph.
        for ch in "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZ.-:/,()%+=".chars() {
            assert!(glyph(ch).is_some_and(|g| g.iter().any(|&r| r != 0)), "{ch}");
        }
    }
}
