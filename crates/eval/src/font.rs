//! The bundled text font of plots and panels.

use std::sync::Once;

use plotters::style::FontStyle;

/// DejaVu Sans (Bitstream Vera licence, `assets/LICENSE-DejaVu`): bundled so that plots need no system fonts.
const DEJAVU_SANS: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
/// The family name plots ask for.
pub const FONT_FAMILY: &str = "sans-serif";

/// Registers the bundled font with plotters once per process.
pub fn ensure_registered() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        // Registration only fails for an unparsable font; the bundled one is fixed at compile time and tested.
        let _ = plotters::style::register_font(FONT_FAMILY, FontStyle::Normal, DEJAVU_SANS);
    });
}

#[cfg(test)]
mod tests {
    use plotters::prelude::*;

    #[test]
    fn text_draws_pixels() {
        super::ensure_registered();
        let mut buf = vec![255u8; 200 * 50 * 3];
        {
            let root = BitMapBackend::with_buffer(&mut buf, (200, 50)).into_drawing_area();
            root.draw_text("Depth 1.5 m", &(super::FONT_FAMILY, 20).into_font().color(&BLACK), (5, 5)).unwrap();
            root.present().unwrap();
        }
        assert!(buf.iter().filter(|&&v| v < 128).count() > 100);
    }
}
