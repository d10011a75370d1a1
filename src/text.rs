//! Text that came from outside (a user's file, a firmware, a child process) on its way into a
//! message, a log line, the job store or an API response: bounded in size and safe to print.
//!
//! Every message that quotes input goes through [`bounded`], so a 20 MB line of NUL bytes in a
//! garment file gives a one-line error, not a 42 MB `error.txt`.

use std::borrow::Cow;

/// How much of a user's input an error message quotes.
pub const QUOTE_BYTES: usize = 200;

/// `text` cut to at most `max` bytes (at a character boundary) with "…" appended when cut.
pub fn bounded(text: &str, max: usize) -> Cow<'_, str> {
    if text.len() <= max {
        return Cow::Borrowed(text);
    }
    let mut end = max;
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    Cow::Owned(format!("{}…", &text[..end]))
}

/// Input quoted in a message: control characters (terminal escape sequences, NUL, …) written as
/// `\u{..}` escapes, at most [`QUOTE_BYTES`] of the original, "…" when cut.
pub fn quote(text: &str) -> String {
    printable(&bounded(text, QUOTE_BYTES))
}

/// `text` with every control character except the tab escaped, so that text from a device or a
/// file cannot move the cursor, recolour or clear an operator's terminal.
pub fn printable(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() && c != '\t' {
            out.extend(c.escape_unicode());
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_text_is_cut_at_a_character_boundary_with_an_ellipsis() {
        assert_eq!(bounded("short", 10), "short");
        assert_eq!(bounded("abcdef", 3), "abc…");
        // 'é' is two bytes: cutting inside it backs off to the boundary.
        assert_eq!(bounded("aé", 2), "a…");
    }

    #[test]
    fn control_characters_are_escaped() {
        assert_eq!(printable("ok\u{1b}[2Jgone\0"), "ok\\u{1b}[2Jgone\\u{0}");
        let nul_line = "\0".repeat(20_000_000);
        assert!(quote(&nul_line).len() < 2000);
    }
}
