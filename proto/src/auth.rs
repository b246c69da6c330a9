//! The token-file format of `--auth-token-file` and of the clients' token files, and what an
//! `authorization: Bearer <token>` header may carry.

/// The tokens of a token file's text: its lines, trimmed, without blank lines and `#` comments.
pub fn token_lines(text: &str) -> impl Iterator<Item = &str> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
}

/// Whether `token` can travel in an `authorization` header: printable ASCII without spaces.
pub fn is_header_safe(token: &[u8]) -> bool {
    token.iter().all(|&b| (0x21..=0x7e).contains(&b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn token_files_skip_blanks_and_comments() {
        let t = "# ops\n\n  alpha  \nbeta\n#gamma\n";
        assert_eq!(token_lines(t).collect::<Vec<_>>(), ["alpha", "beta"]);
        assert!(is_header_safe(b"abc-_.~123"));
        assert!(!is_header_safe(b"has space"));
        assert!(!is_header_safe("é".as_bytes()));
    }
}
