//! Tokens: lower-cased words, numbers, punctuation, and explicit coordinate pairs.

use super::number::{NumberError, not_a_number, read_number, starts_number};

/// A token of the instruction.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Tok {
    /// A lower-case word (letters, digits, inner apostrophes; `5th` is a word).
    W(String),
    /// A number.
    N(f64),
    /// One punctuation character.
    P(char),
    /// An explicit coordinate pair.
    C(f64, f64),
}

/// The tokens of an instruction, each with the characters it came from.
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Tokens {
    pub(super) toks: Vec<Tok>,
    /// Per token: its range of characters in `orig`.
    pub(super) spans: Vec<(usize, usize)>,
    /// The characters as written (`'\0'` where lower-casing added one).
    pub(super) orig: Vec<char>,
}

impl Tokens {
    fn push(&mut self, tok: Tok, start: usize, end: usize) {
        self.toks.push(tok);
        self.spans.push((start, end));
    }

    /// The text of tokens `a..b` as written, spaces collapsed.
    pub(super) fn text(&self, a: usize, b: usize) -> String {
        let (Some(s), Some(e)) = (self.spans.get(a), b.checked_sub(1).and_then(|b| self.spans.get(b))) else {
            return String::new();
        };
        let raw: String = self.orig.get(s.0..e.1).unwrap_or_default().iter().filter(|&&c| c != '\0').collect();
        raw.split_whitespace().collect::<Vec<_>>().join(" ")
    }

    /// Token `k` was written as a name: a capital, then lower case ("Opera", not "OPERA").
    pub(super) fn title_case(&self, k: usize) -> bool {
        let Some(&(s, e)) = self.spans.get(k) else {
            return false;
        };
        let mut letters = self.orig.get(s..e).unwrap_or_default().iter().filter(|c| c.is_alphabetic());
        letters.next().is_some_and(|c| c.is_uppercase()) && letters.all(|c| !c.is_uppercase())
    }
}

/// Ordinal words to their numeric form ("fifth" → "5th").
pub(super) fn ordinal_word(w: &str) -> Option<&'static str> {
    const WORDS: [&str; 20] = [
        "first",
        "second",
        "third",
        "fourth",
        "fifth",
        "sixth",
        "seventh",
        "eighth",
        "ninth",
        "tenth",
        "eleventh",
        "twelfth",
        "thirteenth",
        "fourteenth",
        "fifteenth",
        "sixteenth",
        "seventeenth",
        "eighteenth",
        "nineteenth",
        "twentieth",
    ];
    const NUMS: [&str; 20] = [
        "1st", "2nd", "3rd", "4th", "5th", "6th", "7th", "8th", "9th", "10th", "11th", "12th", "13th", "14th", "15th",
        "16th", "17th", "18th", "19th", "20th",
    ];
    WORDS.iter().position(|x| *x == w).and_then(|i| NUMS.get(i).copied())
}

pub(super) fn normalize_word(w: String) -> String {
    if let Some(o) = ordinal_word(&w) {
        return o.to_owned();
    }
    match w.as_str() {
        "harbour" => "harbor".to_owned(),
        "dont" | "do'nt" => "don't".to_owned(),
        "pls" => "please".to_owned(),
        _ => w,
    }
}

/// Words after which a full stop is an abbreviation, not the end of a sentence.
pub(super) fn is_abbreviation(w: &str) -> bool {
    matches!(w, "st" | "ave" | "av" | "str" | "rd" | "blvd" | "approx" | "dr" | "mr" | "mrs" | "ms" | "no")
}

/// Lower-cased tokens of `text`, every number read whole ([`read_number`]), or the first token
/// that looks like a number but is not one; never panics.
pub(super) fn tokenize(text: &str) -> Result<Tokens, NumberError> {
    let mut chars: Vec<char> = Vec::with_capacity(text.len());
    // The characters as written, aligned with `chars` ('\0' where lower-casing added one).
    let mut orig: Vec<char> = Vec::with_capacity(text.len());
    for c in text.chars() {
        let c = match c {
            '\u{2018}' | '\u{2019}' | '`' | '\u{b4}' => '\'',
            '\u{2010}'..='\u{2015}' | '\u{2212}' => '-',
            '\u{201c}' | '\u{201d}' => '"',
            _ => c,
        };
        for (k, l) in c.to_lowercase().enumerate() {
            chars.push(l);
            orig.push(if k == 0 { c } else { '\0' });
        }
    }
    let at = |i: usize| chars.get(i).copied().unwrap_or(' ');
    let mut out = Tokens::default();
    let n = chars.len();
    let mut i = 0;
    while i < n {
        let c = at(i);
        if starts_number(&chars, i) {
            // One coordinate on its own: the second of an opened pair, or `x=`, `y:`.
            let single = matches!(out.toks.as_slice(), [.., Tok::N(_), Tok::P(',')])
                || matches!(out.toks.as_slice(), [.., Tok::W(w)] | [.., Tok::W(w), Tok::P('=' | ':')] if w == "x" || w == "y");
            let num = read_number(&chars, &orig, i, single)?;
            let digits: String = chars.get(i..num.end).unwrap_or_default().iter().collect();
            let start = i;
            i = num.end;
            let ls = i;
            while i < n && at(i).is_alphabetic() {
                i += 1;
            }
            let letters: String = chars.get(ls..i).unwrap_or_default().iter().collect();
            let ordinal = matches!(letters.as_str(), "st" | "nd" | "rd" | "th");
            if ordinal && num.plain {
                out.push(Tok::W(digits + &letters), start, i);
            } else {
                out.push(Tok::N(num.value), start, num.end);
                if !letters.is_empty() {
                    out.push(Tok::W(normalize_word(letters)), num.end, i);
                }
            }
            continue;
        }
        if c.is_alphanumeric() {
            let start = i;
            while i < n && (at(i).is_alphanumeric() || (at(i) == '\'' && at(i + 1).is_alphabetic())) {
                i += 1;
            }
            if let Some(e) = not_a_number(&chars, &orig, start, i) {
                return Err(e);
            }
            let w: String = chars.get(start..i).unwrap_or_default().iter().collect();
            out.push(Tok::W(normalize_word(w)), start, i);
            continue;
        }
        i += 1;
        if c.is_whitespace() || c == '\'' || c == '"' {
            continue;
        }
        // "north-west", "fire-station", "high-priority": a hyphen inside a word is a space.
        if c == '-' && i >= 2 && at(i - 2).is_alphanumeric() && at(i).is_alphanumeric() {
            continue;
        }
        if c == '.'
            && let Some(Tok::W(w)) = out.toks.last()
            && is_abbreviation(w)
        {
            continue;
        }
        out.push(Tok::P(c), i - 1, i);
    }
    out.orig = orig;
    Ok(out)
}

pub(super) fn is_p(t: Option<&Tok>, set: &[char]) -> bool {
    matches!(t, Some(Tok::P(c)) if set.contains(c))
}

pub(super) fn is_w(t: Option<&Tok>, set: &[&str]) -> bool {
    matches!(t, Some(Tok::W(w)) if set.contains(&w.as_str()))
}

pub(super) fn num(t: Option<&Tok>) -> Option<f64> {
    match t {
        Some(Tok::N(v)) => Some(*v),
        _ => None,
    }
}

/// A coordinate pair starting at `i`: `(x, y, tokens used)`.
pub(super) fn coord_at(t: &[Tok], i: usize) -> Option<(f64, f64, usize)> {
    let mut j = i;
    // "x=420 y=615", "x 420, y 615", "x: 420 and y: 615"
    if is_w(t.get(j), &["x"]) {
        j += 1;
        if is_p(t.get(j), &['=', ':']) {
            j += 1;
        }
        let a = num(t.get(j))?;
        j += 1;
        if is_p(t.get(j), &[',', ';']) {
            j += 1;
        }
        if is_w(t.get(j), &["and"]) {
            j += 1;
        }
        if !is_w(t.get(j), &["y"]) {
            return None;
        }
        j += 1;
        if is_p(t.get(j), &['=', ':']) {
            j += 1;
        }
        let b = num(t.get(j))?;
        return Some((a, b, j + 1 - i));
    }
    // "(420, 615)", "[420 615]"
    let paren = is_p(t.get(j), &['(', '[']);
    if paren {
        j += 1;
    }
    let a = num(t.get(j))?;
    j += 1;
    if is_p(t.get(j), &[',', ';', '/']) {
        j += 1;
    }
    let b = num(t.get(j))?;
    j += 1;
    if paren && is_p(t.get(j), &[')', ']']) {
        j += 1;
    }
    Some((a, b, j - i))
}

/// The tokens with every explicit coordinate pair made one [`Tok::C`].
pub(super) fn extract_coords(t: Tokens) -> Tokens {
    let mut out = Tokens { orig: t.orig, ..Tokens::default() };
    let span = |i: usize| t.spans.get(i).copied().unwrap_or_default();
    let mut i = 0;
    while i < t.toks.len() {
        if let Some((x, y, len)) = coord_at(&t.toks, i) {
            let len = len.max(1);
            out.push(Tok::C(x, y), span(i).0, span(i + len - 1).1);
            i += len;
            continue;
        }
        if let Some(tok) = t.toks.get(i) {
            out.push(tok.clone(), span(i).0, span(i).1);
        }
        i += 1;
    }
    out
}

pub(super) fn words_at(t: &[Tok], i: usize, k: usize) -> Option<Vec<&str>> {
    let mut v = Vec::with_capacity(k);
    for tok in t.get(i..i + k)? {
        match tok {
            Tok::W(w) => v.push(w.as_str()),
            _ => return None,
        }
    }
    Some(v)
}
