//! The number reader (issue 15): every number of an instruction is read whole, or the
//! instruction is bad input naming the token. A number is never read in part.
//!
//! - A number starts at a digit, or at `-`, `+` or `.` directly before a digit when the
//!   character before is not a letter or digit (`x=-5`, `(+5, 7)`, `(.5, 5)`; `150-200` is two
//!   numbers).
//! - Then digits, an optional decimal part (`905.5`), an optional exponent (`1e2`, `2.5E-1`).
//! - A comma directly followed by exactly three digits and then a non-digit (`1,000`) is a
//!   **thousands separator** when the pair-separator reading cannot be meant: a decimal part
//!   follows (`1,000.5`); another group follows (`1,000,000`); the number is the second of a pair
//!   already opened (`(5, 1,000)`) or a lone `x`/`y` value (`x=1,000`); a comma or semicolon and
//!   another number follow (`(1,000, 5)`: as separators that would be three numbers for a pair);
//!   or a count word follows within three words (`1,000 patrol tasks`). Otherwise it separates
//!   the two numbers of a pair (`730,148`), the way operators write coordinates.
//! - Letters right after a number are a unit or an ordinal (`150m`, `5th`), handled by the
//!   tokenizer.
//! - Bad input, naming the token: a hexadecimal, octal or binary prefix (`0x1F4`, `0o17`,
//!   `0b101`); a second decimal point or exponent (`1.2.3`, `1e2e3`); digits after the letters
//!   (`1f4`); a value that is not finite (`1e309`); and `NaN`, `inf`, `infinity` where a number
//!   stands (after `(`, `[`, `,`, `=`, `:`, `/`, a sign or a digit, or before `,`, `)`, `]`, `/`,
//!   `;` or a digit). A finite number outside the map (`1e308`) is read whole and then rejected
//!   as outside the map.

/// Count words after which `1,000` is one number ("1,000 patrol tasks").
pub(super) const COUNT_UNITS: &[&str] =
    &["tasks", "task", "patrols", "inspections", "missions", "jobs", "orders", "copies", "times", "trackings"];

/// A token that looks like a number but is not one the parser reads.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct NumberError {
    /// The token as the user wrote it.
    pub(super) token: String,
    /// Why it is not read.
    pub(super) reason: &'static str,
}

/// A number read whole.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Number {
    pub(super) value: f64,
    /// Index just after the number's last character.
    pub(super) end: usize,
    /// Only digits (no sign, decimal part, exponent or separator): may take an ordinal suffix.
    pub(super) plain: bool,
}

fn digit(c: &[char], i: usize) -> bool {
    c.get(i).is_some_and(char::is_ascii_digit)
}

fn letter_or_digit(c: &[char], i: Option<usize>) -> bool {
    i.and_then(|i| c.get(i)).is_some_and(|c| c.is_alphanumeric())
}

/// True when a number starts at `i` (see the module documentation).
pub(super) fn starts_number(c: &[char], i: usize) -> bool {
    let after_word = letter_or_digit(c, i.checked_sub(1));
    match c.get(i) {
        Some(d) if d.is_ascii_digit() => true,
        Some('-' | '+') if !after_word => digit(c, i + 1) || (c.get(i + 1) == Some(&'.') && digit(c, i + 2)),
        Some('.') if !after_word => digit(c, i + 1),
        _ => false,
    }
}

/// The token starting at `start` as the user wrote it (`orig` is `c` before lower-casing, with
/// `'\0'` where lower-casing added characters), for error messages.
fn token_text(c: &[char], orig: &[char], start: usize) -> String {
    let mut end = start;
    if matches!(c.get(end), Some('-' | '+')) {
        end += 1;
    }
    while c.get(end).is_some_and(|&x| x.is_alphanumeric() || x == '.' || x == '_' || x == ',' && digit(c, end + 1)) {
        end += 1;
    }
    while end > start + 1 && matches!(c.get(end - 1), Some('.')) {
        end -= 1;
    }
    orig.get(start..end).unwrap_or_default().iter().filter(|&&x| x != '\0').collect()
}

/// Skip spaces from `i`.
fn skip_spaces(c: &[char], mut i: usize) -> usize {
    while c.get(i).is_some_and(|x| x.is_whitespace()) {
        i += 1;
    }
    i
}

/// A count word among the next three words after `i`.
fn count_word_follows(c: &[char], mut i: usize) -> bool {
    for _ in 0..3 {
        i = skip_spaces(c, i);
        let s = i;
        while c.get(i).is_some_and(|x| x.is_alphabetic()) {
            i += 1;
        }
        if s == i {
            return false;
        }
        let w: String = c.get(s..i).unwrap_or_default().iter().collect();
        if COUNT_UNITS.contains(&w.as_str()) {
            return true;
        }
    }
    false
}

/// A `,ddd` group at `i` (three digits, then a non-digit).
fn group_at(c: &[char], i: usize) -> bool {
    c.get(i) == Some(&',') && (1..=3).all(|k| digit(c, i + k)) && !digit(c, i + 4)
}

/// Read the number starting at `i` of the lower-cased characters `c` (`starts_number` holds).
/// `single`: the number is one coordinate on its own (the second of an opened pair, or after
/// `x=`), so a `,ddd` group is a thousands separator.
pub(super) fn read_number(c: &[char], orig: &[char], i: usize, single: bool) -> Result<Number, NumberError> {
    let bad = |reason| Err(NumberError { token: token_text(c, orig, i), reason });
    let mut j = i;
    let mut plain = true;
    if matches!(c.get(j), Some('-' | '+')) {
        j += 1;
        plain = false;
    }
    let lead = j;
    while digit(c, j) {
        j += 1;
    }
    if j == lead + 1 && c.get(lead) == Some(&'0') && letter_or_digit(c, Some(j + 1)) {
        match c.get(j) {
            Some('x') => return bad("hexadecimal; write it in decimal"),
            Some('o') => return bad("octal; write it in decimal"),
            Some('b') => return bad("binary; write it in decimal"),
            _ => {}
        }
    }
    let mut text: String = c.get(lead..j).unwrap_or_default().iter().collect();
    // Thousands groups.
    if (1..=3).contains(&(j - lead)) && group_at(c, j) {
        let mut k = j;
        let mut groups = 0;
        while group_at(c, k) {
            k += 4;
            groups += 1;
        }
        let after = skip_spaces(c, k);
        let thousands = groups > 1
            || (c.get(k) == Some(&'.') && digit(c, k + 1))
            || single
            || (matches!(c.get(after), Some(',' | ';')) && starts_number(c, skip_spaces(c, after + 1)))
            || count_word_follows(c, k);
        if thousands {
            text = c.get(lead..k).unwrap_or_default().iter().filter(|&&x| x != ',').collect();
            j = k;
            plain = false;
        }
    }
    if c.get(j) == Some(&'.') && digit(c, j + 1) {
        let s = j;
        j += 1;
        while digit(c, j) {
            j += 1;
        }
        text.extend(c.get(s..j).unwrap_or_default());
        plain = false;
    }
    let exponent = |j: usize| {
        c.get(j) == Some(&'e') && (digit(c, j + 1) || (matches!(c.get(j + 1), Some('+' | '-')) && digit(c, j + 2)))
    };
    if exponent(j) {
        let s = j;
        j += 2;
        while digit(c, j) {
            j += 1;
        }
        text.extend(c.get(s..j).unwrap_or_default());
        plain = false;
    }
    if (c.get(j) == Some(&'.') && digit(c, j + 1)) || exponent(j) {
        return bad("two decimal points or exponents");
    }
    let mut l = j;
    while c.get(l).is_some_and(|x| x.is_alphabetic()) {
        l += 1;
    }
    if l > j && digit(c, l) {
        return bad("letters inside the digits");
    }
    let sign = if c.get(i) == Some(&'-') { -1.0 } else { 1.0 };
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(Number { value: sign * v, end: j, plain }),
        _ => bad("too large to be finite"),
    }
}

/// `NaN`, `inf` or `infinity` at `[s, e)` of `c`, standing where a number would: an error.
pub(super) fn not_a_number(c: &[char], orig: &[char], s: usize, e: usize) -> Option<NumberError> {
    let w: String = c.get(s..e).unwrap_or_default().iter().collect();
    if !matches!(w.as_str(), "nan" | "inf" | "infinity") {
        return None;
    }
    let mut p = s;
    while p > 0 && c.get(p - 1).is_some_and(|x| x.is_whitespace()) {
        p -= 1;
    }
    let before = p.checked_sub(1).and_then(|p| c.get(p)).copied();
    let after = c.get(skip_spaces(c, e)).copied();
    let numeric_before = before.is_some_and(|b| "([,=:/;-+".contains(b) || b.is_ascii_digit());
    let numeric_after = after.is_some_and(|a| ",)]/;".contains(a) || a.is_ascii_digit());
    let signed = matches!(before, Some('-' | '+')) && p == s;
    (numeric_before || numeric_after).then(|| NumberError {
        token: orig.get(if signed { s - 1 } else { s }..e).unwrap_or_default().iter().filter(|&&x| x != '\0').collect(),
        reason: "not a finite number",
    })
}
