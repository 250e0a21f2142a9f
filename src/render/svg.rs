//! A tiny SVG writer: number formatting, escaping, the document frame.

use std::fmt::Write;

/// Formats a coordinate with at most two decimals, trailing zeros dropped
/// (pictures of 10^5 bonds stay a few MB).
pub fn num(x: f64) -> String {
    if !x.is_finite() {
        return "0".to_string();
    }
    let mut s = format!("{:.2}", x);
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" {
        s = "0".to_string();
    }
    s
}

/// Escapes text for XML content and attribute values.
pub fn esc(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            _ => out.push(c),
        }
    }
    out
}

/// A value for a tick label or a legend: compact, 3 significant digits.
pub fn value(x: f64) -> String {
    if x == 0.0 {
        return "0".to_string();
    }
    if !x.is_finite() {
        return "n/a".to_string();
    }
    let a = x.abs();
    if (1e-2..1e4).contains(&a) {
        let digits = (2 - a.log10().floor() as i32).max(0) as usize;
        let s = format!("{:.*}", digits, x);
        trim_fraction(s)
    } else {
        let s = format!("{:.2e}", x);
        // 1.50e-3 -> 1.5e-3
        match s.split_once('e') {
            Some((m, e)) => format!("{}e{}", trim_fraction(m.to_string()), e),
            None => s,
        }
    }
}

fn trim_fraction(mut s: String) -> String {
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    s
}

/// An SVG document being written.
pub struct Doc {
    pub buf: String,
}

impl Doc {
    /// Opens a document of `w` x `h` pixels with a white background.
    pub fn new(w: f64, h: f64, title: &str) -> Doc {
        let mut buf = String::with_capacity(1 << 16);
        let _ = write!(
            buf,
            concat!(
                r#"<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}" height="{h}" "#,
                r#"viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Helvetica, Arial, sans-serif" font-size="12">"#,
                "\n<title>{t}</title>\n",
                r#"<rect x="0" y="0" width="{w}" height="{h}" fill="white"/>"#,
                "\n"
            ),
            w = num(w),
            h = num(h),
            t = esc(title)
        );
        Doc { buf }
    }

    /// Appends raw markup.
    pub fn raw(&mut self, s: &str) {
        self.buf.push_str(s);
    }

    /// A text element.
    pub fn text(&mut self, x: f64, y: f64, anchor: &str, extra: &str, s: &str) {
        let _ = writeln!(
            self.buf,
            r#"<text x="{}" y="{}" text-anchor="{}" {}>{}</text>"#,
            num(x),
            num(y),
            anchor,
            extra,
            esc(s)
        );
    }

    pub fn finish(mut self) -> String {
        self.buf.push_str("</svg>\n");
        self.buf
    }
}

impl Write for Doc {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.buf.push_str(s);
        Ok(())
    }
}
