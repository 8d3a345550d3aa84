//! The plot font: DejaVu Sans (assets/DejaVuSans.ttf, compiled in), registered with plotters as
//! the `"sans-serif"` family. Call [`ensure_sans_serif`] before drawing text; it registers the
//! font on the first call only.
use std::sync::Once;

use plotters::style::FontStyle;

/// The font file's bytes.
pub const DEJAVU_SANS: &[u8] = include_bytes!("../../../assets/DejaVuSans.ttf");

static ONCE: Once = Once::new();

/// Register DejaVu Sans as plotters' `"sans-serif"` (normal style), once per process. A failure
/// leaves text undrawn but plots themselves intact, so it is not reported.
pub fn ensure_sans_serif() {
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, DEJAVU_SANS);
    });
}

#[cfg(test)]
mod tests {
    use plotters::style::{FontDesc, FontFamily};

    #[test]
    fn registered_font_measures_text() {
        super::ensure_sans_serif();
        super::ensure_sans_serif();
        let f = FontDesc::new(
            FontFamily::SansSerif,
            20.0,
            plotters::style::FontStyle::Normal,
        );
        let r = f.box_size("curb");
        assert!(matches!(r, Ok((w, h)) if w > 20 && h > 5), "{r:?}");
    }
}
