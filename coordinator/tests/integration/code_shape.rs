//! The shape of the code: no function in the simulator (`world`), the agent (`uav-agent`) or
//! the shared map crate (`citymap`) grows past [`MAX_LINES`] lines (issue 12).
//!
//! A function's length is counted from the line of its `fn` keyword to the line of the brace
//! that closes its body, both included (doc comments and attributes above it are not counted;
//! a nested function or closure counts towards its enclosing function too). Functions inside
//! a `#[cfg(test)]` module are skipped: test bodies are lists of cases and are read one
//! assertion at a time. The scanner is a small lexer, not a parser: it skips comments (line,
//! nested block), string literals (plain, byte, raw with any number of `#`) and character
//! literals, and tells lifetimes from characters, which is all that braces in this codebase
//! hide behind.

use std::path::Path;

use test_support::{files_under, workspace_root};

/// The most lines one function may take.
const MAX_LINES: usize = 120;

/// The source folders checked, relative to the workspace root.
const CHECKED: [&str; 3] = ["world/src", "uav-agent/src", "citymap/src"];

/// One function found in a source text.
#[derive(Clone, Debug, PartialEq)]
struct Function {
    name: String,
    /// 1-based line of the `fn` keyword.
    line: usize,
    /// Lines from the `fn` keyword to the closing brace, both included.
    lines: usize,
}

/// Source text with comments, string and char literals blanked out (replaced by spaces,
/// newlines kept), so that the braces left are the code's own.
fn blank_literals(src: &str) -> Vec<char> {
    let s: Vec<char> = src.chars().collect();
    let mut out = s.clone();
    let blank = |out: &mut Vec<char>, from: usize, to: usize| {
        for c in &mut out[from..to.min(s.len())] {
            if *c != '\n' {
                *c = ' ';
            }
        }
    };
    let is_ident = |c: char| c.is_alphanumeric() || c == '_';
    let mut i = 0;
    while i < s.len() {
        let c = s[i];
        let next = s.get(i + 1).copied();
        let prev_ident = i > 0 && is_ident(s[i - 1]);
        if c == '/' && next == Some('/') {
            let end = s[i..].iter().position(|&c| c == '\n').map_or(s.len(), |k| i + k);
            blank(&mut out, i, end);
            i = end;
        } else if c == '/' && next == Some('*') {
            let (mut depth, mut j) = (1, i + 2);
            while j < s.len() && depth > 0 {
                if s[j] == '/' && s.get(j + 1) == Some(&'*') {
                    depth += 1;
                    j += 2;
                } else if s[j] == '*' && s.get(j + 1) == Some(&'/') {
                    depth -= 1;
                    j += 2;
                } else {
                    j += 1;
                }
            }
            blank(&mut out, i, j);
            i = j;
        } else if (c == 'r' || (c == 'b' && next == Some('r'))) && !prev_ident && raw_string_at(&s, i).is_some() {
            let end = raw_string_at(&s, i).unwrap_or(s.len());
            blank(&mut out, i, end);
            i = end;
        } else if c == '"' {
            let mut j = i + 1;
            while j < s.len() && s[j] != '"' {
                j += if s[j] == '\\' { 2 } else { 1 };
            }
            blank(&mut out, i, j + 1);
            i = j + 1;
        } else if c == '\'' {
            // A char literal ('x', '\n', '\u{7b}', '{') or a lifetime / label ('a, 'static).
            let end = if next == Some('\\') {
                // The escaped character itself may be a quote ('\''): look past it.
                s.get(i + 3..).and_then(|rest| rest.iter().position(|&c| c == '\'')).map(|k| i + 3 + k + 1)
            } else if s.get(i + 2) == Some(&'\'') {
                Some(i + 3)
            } else {
                None
            };
            match end {
                Some(end) => {
                    blank(&mut out, i, end);
                    i = end;
                }
                None => i += 1,
            }
        } else {
            i += 1;
        }
    }
    out
}

/// If a raw string (`r"…"`, `r#"…"#`, `br##"…"##`) starts at `i`, the index just past it.
fn raw_string_at(s: &[char], i: usize) -> Option<usize> {
    let mut j = i + if s[i] == 'b' { 2 } else { 1 };
    let mut hashes = 0;
    while s.get(j) == Some(&'#') {
        hashes += 1;
        j += 1;
    }
    if s.get(j) != Some(&'"') {
        return None;
    }
    j += 1;
    while j < s.len() {
        if s[j] == '"' && (1..=hashes).all(|k| s.get(j + k) == Some(&'#')) {
            return Some(j + 1 + hashes);
        }
        j += 1;
    }
    Some(s.len())
}

/// The `{` … `}` block opening at `open`: the index of its closing brace.
fn matching_brace(code: &[char], open: usize) -> Option<usize> {
    let mut depth = 0usize;
    for (j, &c) in code.iter().enumerate().skip(open) {
        match c {
            '{' => depth += 1,
            '}' => {
                depth -= 1;
                if depth == 0 {
                    return Some(j);
                }
            }
            _ => {}
        }
    }
    None
}

/// Every function with a body in `src`, outside `#[cfg(test)]` modules.
fn functions(src: &str) -> Vec<Function> {
    let code = blank_literals(src);
    let line_of = |k: usize| 1 + code[..k].iter().filter(|&&c| c == '\n').count();
    let is_ident = |c: char| c.is_alphanumeric() || c == '_';
    let word_at = |k: usize, w: &str| {
        let w: Vec<char> = w.chars().collect();
        code.get(k..k + w.len()) == Some(&w[..])
            && (k == 0 || !is_ident(code[k - 1]))
            && code.get(k + w.len()).is_none_or(|&c| !is_ident(c))
    };
    let text: String = code.iter().collect();
    // Test modules: `#[cfg(test)]` then `mod name {`; their blocks are skipped.
    let mut skipped: Vec<(usize, usize)> = Vec::new();
    for (byte, _) in text.match_indices("#[cfg(test)]") {
        let at = text[..byte].chars().count() + "#[cfg(test)]".len();
        let Some(open) = code[at..].iter().position(|&c| c == ';' || c == '{').map(|k| at + k) else { continue };
        let head: String = code[at..open].iter().collect();
        if code[open] == '{'
            && head.split_whitespace().next() == Some("mod")
            && let Some(close) = matching_brace(&code, open)
        {
            skipped.push((at, close));
        }
    }
    let mut found = Vec::new();
    for k in 0..code.len() {
        if !word_at(k, "fn") || skipped.iter().any(|&(a, b)| (a..=b).contains(&k)) {
            continue;
        }
        // `fn name` (a function), not `fn(…)` (a pointer type).
        let name: String =
            code[k + 2..].iter().skip_while(|c| c.is_whitespace()).take_while(|&&c| is_ident(c)).collect();
        if name.is_empty() {
            continue;
        }
        // The body opens at the first `{` outside parentheses and brackets; a `;` there
        // first means a declaration without a body (a trait method).
        let mut depth = 0i32;
        let mut open = None;
        for (j, &c) in code.iter().enumerate().skip(k) {
            match c {
                '(' | '[' => depth += 1,
                ')' | ']' => depth -= 1,
                ';' if depth == 0 => break,
                '{' if depth == 0 => {
                    open = Some(j);
                    break;
                }
                _ => {}
            }
        }
        if let Some(close) = open.and_then(|o| matching_brace(&code, o)) {
            let line = line_of(k);
            found.push(Function { name, line, lines: line_of(close) - line + 1 });
        }
    }
    found
}

/// `path:line fn name (n lines)` for every function of the checked crates over the limit.
fn too_long(root: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for dir in CHECKED {
        for file in files_under(&root.join(dir), "rs") {
            let src = std::fs::read_to_string(&file).unwrap_or_else(|e| panic!("cannot read {}: {e}", file.display()));
            let rel = file.strip_prefix(root).unwrap_or(&file).display().to_string();
            out.extend(
                functions(&src)
                    .into_iter()
                    .filter(|f| f.lines > MAX_LINES)
                    .map(|f| format!("{rel}:{} fn {} ({} lines)", f.line, f.name, f.lines)),
            );
        }
    }
    out
}

#[test]
fn no_function_in_the_world_the_agent_or_citymap_is_longer_than_120_lines() {
    let sut = too_long(&workspace_root());
    assert!(sut.is_empty(), "functions over {MAX_LINES} lines (split them into named stages):\n{}", sut.join("\n"));
}

#[test]
fn the_scan_sees_every_checked_crate() {
    let root = workspace_root();
    for dir in CHECKED {
        let files = files_under(&root.join(dir), "rs");
        let n: usize = files.iter().map(|f| functions(&std::fs::read_to_string(f).unwrap_or_default()).len()).sum();
        assert!(n > 20, "{dir}: only {n} functions found in {} files", files.len());
    }
}

#[test]
fn braces_in_strings_chars_and_comments_do_not_end_a_function() {
    let src = r####"
fn tricky<'a>(x: &'a str) -> [u8; 2] {
    let _ = "}}}";                // }
    let _ = '}';
    let _ = b'{';
    let _ = ['\'','}'];
    let _ = '\u{7d}';
    let _ = r#"}"# ;
    let _ = br##"}"#}"##;
    /* } /* nested } */ } */
    let _ = "escaped \" }";
    'outer: loop { break 'outer; }
    [0; 2]
}

fn after() {}
"####;
    let sut = functions(src);
    let names: Vec<(&str, usize, usize)> = sut.iter().map(|f| (f.name.as_str(), f.line, f.lines)).collect();
    assert_eq!(names, vec![("tricky", 2, 13), ("after", 16, 1)]);
}

#[test]
fn a_long_function_is_reported_and_test_modules_and_declarations_are_not() {
    let body = "    let x = 1;\n".repeat(MAX_LINES);
    let src = format!(
        "trait T {{ fn declared(&self); }}\nfn long() {{\n{body}}}\nfn ptr(f: fn(u32) -> u32) -> u32 {{ f(1) }}\n\
         #[cfg(test)]\nmod tests {{\n    fn long_test() {{\n{body}    }}\n}}\n"
    );
    let sut = functions(&src);
    let names: Vec<(&str, usize)> = sut.iter().map(|f| (f.name.as_str(), f.lines)).collect();
    assert_eq!(names, vec![("long", MAX_LINES + 2), ("ptr", 1)]);
}
