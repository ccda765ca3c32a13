//! Plain-text helpers for drawing: word wrap to a column count, cutting with an ellipsis.

/// Greedy word wrap to `width` columns (words longer than a row are cut).
pub fn wrap(text: &str, width: usize) -> Vec<String> {
    let width = width.max(1);
    let mut rows = Vec::new();
    let mut row = String::new();
    let mut row_len = 0;
    for word in text.split_whitespace() {
        let mut word: Vec<char> = word.chars().collect();
        loop {
            let sep = usize::from(row_len > 0);
            if row_len + sep + word.len() <= width {
                if sep == 1 {
                    row.push(' ');
                }
                row.extend(word.iter());
                row_len += sep + word.len();
                break;
            }
            if row_len > 0 {
                rows.push(std::mem::take(&mut row));
                row_len = 0;
                continue;
            }
            let rest = word.split_off(width);
            rows.push(word.iter().collect());
            word = rest;
        }
    }
    if row_len > 0 || rows.is_empty() {
        rows.push(row);
    }
    rows
}

/// `text` cut to `width` columns, ending in "…" when cut.
pub fn ellipsize(text: &str, width: usize) -> String {
    if text.chars().count() <= width {
        return text.to_string();
    }
    let mut out: String = text.chars().take(width.saturating_sub(1)).collect();
    if width > 0 {
        out.push('…');
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_breaks_at_words_and_cuts_long_words() {
        assert_eq!(
            wrap("spoon missed the bowl", 11),
            vec!["spoon", "missed the", "bowl"]
        );
        assert_eq!(wrap("abcdefghij", 4), vec!["abcd", "efgh", "ij"]);
        assert_eq!(wrap("", 5), vec![""]);
    }

    #[test]
    fn ellipsize_cuts_only_what_does_not_fit() {
        assert_eq!(ellipsize("armed", 5), "armed");
        assert_eq!(ellipsize("armed: Teleop", 6), "armed…");
        assert_eq!(ellipsize("x", 0), "");
    }
}
