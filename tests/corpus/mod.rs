//! A deterministic generator of broken config files: seeded mutants of a preset's text, one
//! mutation each, in named classes (for `tests/config_corpus.rs`).

/// A mutant: its class, what was done, and the file's bytes (not always UTF-8).
pub struct Mutant {
    /// The class of mutation, e.g. `nan`, `wrong_type_string`.
    pub class: &'static str,
    /// What was done, e.g. `line 12: 0.001 -> nan`.
    pub what: String,
    /// The mutated file.
    pub bytes: Vec<u8>,
}

/// SplitMix64: small, seeded, the same sequence everywhere.
pub struct Rng(u64);

impl Rng {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    /// The next number.
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// A number in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    /// One of `xs` (non-empty).
    pub fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len())]
    }
}

/// One of the words `xs` (non-empty).
fn word(rng: &mut Rng, xs: &[&'static str]) -> &'static str {
    xs[rng.below(xs.len())]
}

/// A token of a value on a `key = value` line.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Tok {
    Int,
    Float,
    Str,
}

/// A value token: its line, byte range in the line and kind.
#[derive(Clone, Copy, Debug)]
struct Site {
    line: usize,
    start: usize,
    end: usize,
    tok: Tok,
}

/// An array literal on one line: its line and the byte range from `[` to `]`.
#[derive(Clone, Copy, Debug)]
struct ArraySite {
    line: usize,
    start: usize,
    end: usize,
}

/// What a preset's lines hold.
struct Anatomy {
    lines: Vec<String>,
    /// Lines `key = value` (outside a multi-line value).
    keys: Vec<usize>,
    /// Lines `[table]` or `[[array]]`.
    headers: Vec<usize>,
    values: Vec<Site>,
    arrays: Vec<ArraySite>,
}

/// The part of a line before its comment (a `#` outside a string).
fn code_len(line: &str) -> usize {
    let mut in_str = false;
    for (i, c) in line.char_indices() {
        match c {
            '"' => in_str = !in_str,
            '#' if !in_str => return i,
            _ => {}
        }
    }
    line.len()
}

fn anatomy(src: &str) -> Anatomy {
    let lines: Vec<String> = src.lines().map(str::to_string).collect();
    let mut a = Anatomy {
        lines: lines.clone(),
        keys: Vec::new(),
        headers: Vec::new(),
        values: Vec::new(),
        arrays: Vec::new(),
    };
    let mut depth = 0i32; // open brackets of a multi-line value
    for (n, line) in lines.iter().enumerate() {
        let code = &line[..code_len(line)];
        let t = code.trim_start();
        if depth == 0 && t.starts_with('[') {
            a.headers.push(n);
            continue;
        }
        let Some(eq) = code.find('=') else {
            depth += bracket_balance(code);
            continue;
        };
        if depth == 0 {
            a.keys.push(n);
        }
        let b = code.as_bytes();
        let mut i = eq + 1;
        let mut stack = Vec::new();
        while i < b.len() {
            let c = b[i];
            if c == b'"' {
                let end = code[i + 1..].find('"').map_or(b.len(), |e| i + 1 + e + 1);
                a.values.push(Site {
                    line: n,
                    start: i,
                    end,
                    tok: Tok::Str,
                });
                i = end;
                continue;
            }
            if c == b'[' {
                stack.push(i);
            } else if c == b']' {
                if let Some(s) = stack.pop() {
                    a.arrays.push(ArraySite {
                        line: n,
                        start: s,
                        end: i + 1,
                    });
                }
            } else if (c.is_ascii_digit() || c == b'-' || c == b'+')
                && (i == 0 || matches!(b[i - 1], b' ' | b'=' | b'[' | b',' | b'{'))
            {
                let end = code[i..]
                    .find(|ch: char| !(ch.is_ascii_alphanumeric() || "+-._".contains(ch)))
                    .map_or(b.len(), |e| i + e);
                let text = &code[i..end];
                let tok = if text.contains(['.', 'e', 'E']) {
                    Tok::Float
                } else {
                    Tok::Int
                };
                if text.chars().any(|c| c.is_ascii_digit()) {
                    a.values.push(Site {
                        line: n,
                        start: i,
                        end,
                        tok,
                    });
                }
                i = end;
                continue;
            }
            i += 1;
        }
        depth += stack.len() as i32;
    }
    a
}

fn bracket_balance(code: &str) -> i32 {
    code.chars()
        .map(|c| match c {
            '[' | '{' => 1,
            ']' | '}' => -1,
            _ => 0,
        })
        .sum()
}

fn join(lines: &[String]) -> Vec<u8> {
    let mut s = lines.join("\n");
    s.push('\n');
    s.into_bytes()
}

fn replace_site(a: &Anatomy, s: Site, with: &str) -> (Vec<u8>, String) {
    let mut lines = a.lines.clone();
    let l = &lines[s.line];
    let old = l[s.start..s.end].to_string();
    lines[s.line] = format!("{}{with}{}", &l[..s.start], &l[s.end..]);
    (
        join(&lines),
        format!("line {}: {old} -> {with}", s.line + 1),
    )
}

/// The mutation classes, in the order [`mutants`] cycles through them.
pub const CLASSES: &[&str] = &[
    "delete_key",
    "wrong_type_string",
    "wrong_type_bool",
    "wrong_type_table",
    "wrong_type_number",
    "nan",
    "inf",
    "huge",
    "negative",
    "zero",
    "huge_int",
    "array_extra",
    "array_missing",
    "unknown_key",
    "empty_string",
    "bad_choice",
    "duplicate_table",
    "delete_header",
    "truncate",
    "non_utf8",
    "mode",
    "fault",
];

/// One mutant of class `class` of `src`, or `None` when the preset has nothing to mutate
/// that way.
fn mutate(class: &'static str, a: &Anatomy, src: &str, rng: &mut Rng) -> Option<Mutant> {
    let of = |tok: &[Tok]| -> Vec<Site> {
        a.values
            .iter()
            .copied()
            .filter(|s| tok.contains(&s.tok))
            .collect()
    };
    let nums = of(&[Tok::Int, Tok::Float]);
    let strs = of(&[Tok::Str]);
    let site = |rng: &mut Rng, xs: &[Site]| (!xs.is_empty()).then(|| *rng.pick(xs));
    let (bytes, what) = match class {
        "delete_key" => {
            let n = *rng.pick(&a.keys);
            let mut lines = a.lines.clone();
            let old = lines.remove(n);
            (join(&lines), format!("line {}: deleted `{old}`", n + 1))
        }
        "wrong_type_string" => replace_site(a, site(rng, &nums)?, "\"x\""),
        "wrong_type_bool" => replace_site(a, site(rng, &nums)?, "true"),
        "wrong_type_table" => replace_site(a, site(rng, &nums)?, "{ a = 1 }"),
        "wrong_type_number" => replace_site(a, site(rng, &strs)?, "1"),
        "nan" => replace_site(a, site(rng, &nums)?, word(rng, &["nan", "-nan"])),
        "inf" => replace_site(a, site(rng, &nums)?, word(rng, &["inf", "-inf"])),
        "huge" => replace_site(
            a,
            site(rng, &nums)?,
            word(rng, &["1e300", "-1e300", "1e20"]),
        ),
        "negative" => {
            let s = site(rng, &nums)?;
            let text = &a.lines[s.line][s.start..s.end];
            let neg = match text.strip_prefix('-') {
                Some(t) => t.to_string(),
                None => format!("-{}", text.trim_start_matches('+')),
            };
            replace_site(a, s, &neg)
        }
        "zero" => {
            let s = site(rng, &nums)?;
            replace_site(a, s, if s.tok == Tok::Int { "0" } else { "0.0" })
        }
        "huge_int" => {
            let ints = of(&[Tok::Int]);
            replace_site(
                a,
                site(rng, &ints)?,
                word(rng, &["9223372036854775807", "4294967296", "65536", "-1"]),
            )
        }
        "array_extra" | "array_missing" => {
            if a.arrays.is_empty() {
                return None;
            }
            let arr = *rng.pick(&a.arrays);
            let l = &a.lines[arr.line];
            let inner = &l[arr.start + 1..arr.end - 1];
            let elems: Vec<&str> = inner
                .split(',')
                .map(str::trim)
                .filter(|e| !e.is_empty())
                .collect();
            if elems.iter().any(|e| e.contains(['[', '{'])) {
                return None;
            }
            let new: Vec<&str> = if class == "array_extra" {
                let mut v = elems.clone();
                v.push(elems.last().copied().unwrap_or("1.0"));
                v
            } else {
                elems[..elems.len().saturating_sub(1)].to_vec()
            };
            let with = format!("[{}]", new.join(", "));
            let mut lines = a.lines.clone();
            lines[arr.line] = format!("{}{with}{}", &l[..arr.start], &l[arr.end..]);
            (
                join(&lines),
                format!("line {}: [{inner}] -> {with}", arr.line + 1),
            )
        }
        "unknown_key" => {
            let mut lines = a.lines.clone();
            let at = if a.headers.is_empty() || rng.below(4) == 0 {
                0
            } else {
                *rng.pick(&a.headers) + 1
            };
            lines.insert(at, "bogus_key_s = 1.0".into());
            (
                join(&lines),
                format!("line {}: inserted bogus_key_s", at + 1),
            )
        }
        "empty_string" => replace_site(a, site(rng, &strs)?, "\"\""),
        "bad_choice" => replace_site(a, site(rng, &strs)?, "\"bogus\""),
        "duplicate_table" => {
            let h = *rng.pick(&a.headers);
            let mut lines = a.lines.clone();
            let header = lines[h].clone();
            lines.push(header.clone());
            (join(&lines), format!("appended a copy of `{header}`"))
        }
        "delete_header" => {
            let h = *rng.pick(&a.headers);
            let mut lines = a.lines.clone();
            let old = lines.remove(h);
            (join(&lines), format!("line {}: deleted `{old}`", h + 1))
        }
        "truncate" => {
            let mut at = rng.below(src.len());
            while !src.is_char_boundary(at) {
                at -= 1;
            }
            (src.as_bytes()[..at].to_vec(), format!("cut at byte {at}"))
        }
        "non_utf8" => {
            let mut b = src.as_bytes().to_vec();
            let mut at = rng.below(b.len());
            while !src.is_char_boundary(at) {
                at -= 1;
            }
            let bad = *rng.pick(&[0xFFu8, 0xC3, 0x80]);
            b.insert(at, bad);
            (b, format!("byte {bad:#04x} inserted at {at}"))
        }
        "mode" => {
            let mode = *rng.pick(&["lockstep", "triggered", "timer"]);
            let mut lines = a.lines.clone();
            match lines
                .iter()
                .position(|l| l.trim_start().starts_with("mode ="))
            {
                Some(n) => lines[n] = format!("mode = \"{mode}\""),
                None => lines.push(format!("[realtime]\nmode = \"{mode}\"")),
            }
            (join(&lines), format!("realtime.mode = {mode}"))
        }
        "fault" => {
            let kind = *rng.pick(&[
                "nan",
                "inf",
                "spike",
                "freeze",
                "seq_back",
                "duplicate",
                "seq_jump",
                "time_back",
                "layout",
                "flag",
                "drop",
                "delay",
                "stop",
                "overrun",
            ]);
            let at = *rng.pick(&["0.0", "0.01", "1.0", "1e9"]);
            let mut lines = a.lines.clone();
            lines.push(format!("[[faults]]\nkind = \"{kind}\"\nat_s = {at}"));
            (join(&lines), format!("[[faults]] {kind} at {at}"))
        }
        _ => unreachable!("class {class}"),
    };
    Some(Mutant { class, what, bytes })
}

/// `per_class` mutants of each class of the preset `src` (fewer when the preset has nothing
/// to mutate that way), from `seed`.
pub fn mutants(src: &str, seed: u64, per_class: usize) -> Vec<Mutant> {
    let a = anatomy(src);
    let mut rng = Rng::new(seed);
    let mut out = Vec::new();
    for class in CLASSES {
        for _ in 0..per_class {
            if let Some(m) = mutate(class, &a, src, &mut rng) {
                out.push(m);
            }
        }
    }
    out
}
