//! Generated tables inside hand-written docs: the benches (`kernels_bench`, `latency`,
//! `aeronav train bench --write`) rewrite only the block between their markers, so the prose
//! around a table is never lost and a table never lands where a reader does not expect it.

/// The markers of block `name`.
fn markers(name: &str) -> (String, String) {
    (
        format!("<!-- {name}:begin -->"),
        format!("<!-- {name}:end -->"),
    )
}

/// `doc` with the text between `<!-- {name}:begin -->` and `<!-- {name}:end -->` replaced by
/// `body`; `None` when the markers are missing or out of order.
pub fn splice_marked(doc: &str, name: &str, body: &str) -> Option<String> {
    let (begin, end) = markers(name);
    let a = doc.find(&begin)?;
    let b = doc.find(&end)?;
    (a < b).then(|| format!("{}{begin}\n{body}{}", &doc[..a], &doc[b..]))
}

/// The text between block `name`'s markers, trimmed (what a generated page copies from a
/// hand-written one); `None` when the markers are missing or out of order.
pub fn marked<'a>(doc: &'a str, name: &str) -> Option<&'a str> {
    let (begin, end) = markers(name);
    let a = doc.find(&begin)? + begin.len();
    let b = doc[a..].find(&end)? + a;
    Some(doc[a..b].trim())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// MOD-016 (and TRN-028): a generated table replaces only the text between its markers; a
    /// file without them (or with them out of order) is refused, never appended to.
    #[test]
    fn mod_016_generated_table_replaces_only_its_marked_block() {
        let doc = "# T\nbefore\n<!-- t:begin -->\nold\n<!-- t:end -->\nafter\n";
        let new = splice_marked(doc, "t", "| new |\n").unwrap();
        assert_eq!(
            new,
            "# T\nbefore\n<!-- t:begin -->\n| new |\n<!-- t:end -->\nafter\n"
        );
        assert_eq!(splice_marked(&new, "t", "| new |\n").unwrap(), new);
        assert!(splice_marked("no markers", "t", "x").is_none());
        assert!(splice_marked("<!-- t:end --> <!-- t:begin -->", "t", "x").is_none());
        assert!(splice_marked(doc, "other", "x").is_none());
        assert_eq!(marked(&new, "t"), Some("| new |"));
        assert_eq!(marked("<!-- t:end --> <!-- t:begin -->", "t"), None);
        assert_eq!(marked(doc, "other"), None);
    }
}
