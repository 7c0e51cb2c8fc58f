//! Tables as CSV text, quoted by the `csv` crate: a field holding a comma, a quote or a line
//! break is quoted (and its quotes doubled), so every CSV the project writes reads back as
//! written. Plain fields are written as they are, so files without such fields are the same
//! bytes as before.

/// The CSV text of `header` (no header line when empty) and `rows`.
pub fn csv_text<R, F>(header: &[&str], rows: R) -> String
where
    R: IntoIterator,
    R::Item: IntoIterator<Item = F>,
    F: AsRef<[u8]>,
{
    // A flexible writer into memory has no error to report: it takes rows of any length,
    // and writing into a Vec cannot fail.
    let mut w = csv::WriterBuilder::new().flexible(true).from_writer(Vec::new());
    if !header.is_empty() {
        let _ = w.write_record(header);
    }
    for row in rows {
        let _ = w.write_record(row);
    }
    let bytes = w.into_inner().unwrap_or_default();
    // Every field came in as text or as bytes of text: the output is UTF-8.
    String::from_utf8(bytes).unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read_back(text: &str) -> Vec<Vec<String>> {
        csv::ReaderBuilder::new()
            .has_headers(false)
            .from_reader(text.as_bytes())
            .records()
            .map(|r| r.map(|r| r.iter().map(str::to_owned).collect()).unwrap_or_default())
            .collect()
    }

    #[test]
    fn plain_fields_are_written_as_they_are() {
        let sut = csv_text(&["a", "b"], [["1", "x y"], ["2.5", ""]]);
        assert_eq!(sut, "a,b\n1,x y\n2.5,\n");
        assert_eq!(csv_text(&[], [["1", "2"]]), "1,2\n", "no header line");
    }

    #[test]
    fn a_field_with_a_comma_a_quote_or_a_line_break_round_trips() {
        let rows = [["instruction 3", "Oak St, 5th Ave"], ["say \"hi\"", "two\nlines"]];
        let sut = csv_text(&["origin", "place"], rows);
        assert!(sut.contains("\"Oak St, 5th Ave\"") && sut.contains("\"say \"\"hi\"\"\""), "{sut}");
        let back = read_back(&sut);
        assert_eq!(back[0], ["origin", "place"]);
        assert_eq!(back[1..], rows.map(|r| r.map(str::to_owned).to_vec()));
    }
}
