//! What every loader's one-line error shares: a TOML parse error located by line and
//! column without the source line the `toml` crate would echo (a 100 KB line made a
//! 100 KB error), and numbers printed as a person reads them (`1e308`, not 309 digits).

use std::fmt;

/// A name that is not one of a setting's choices (`--collision paperr`, `--engine
/// rapeir`, `--ik tabels`): every enum parsed from a flag or a file refuses with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("expected {expected}, found {found:?}")]
pub struct UnknownName {
    /// The choices, e.g. `certified or paper`.
    pub expected: &'static str,
    pub found: String,
}

/// `name()`, `Display` and `FromStr` of a fieldless enum whose variants files and flags
/// name: `named_choices!(Method, "rfc or ga", { Method::Rfc => "rfc", Method::Ga => "ga" })`.
/// Parsing refuses any other name with [`UnknownName`] listing `expected`.
#[macro_export]
macro_rules! named_choices {
    ($ty:ty, $expected:literal, { $($variant:path => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// The name files and flags use.
            pub fn name(self) -> &'static str {
                match self {
                    $($variant => $name,)+
                }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $ty {
            type Err = $crate::diagnostics::UnknownName;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                match s {
                    $($name => Ok($variant),)+
                    _ => Err($crate::diagnostics::UnknownName {
                        expected: $expected,
                        found: s.to_owned(),
                    }),
                }
            }
        }
    };
}

/// `line L, column C: message` of a TOML parse error in `text` (no source excerpt; the
/// message on one line).
pub fn toml_error(text: &str, e: &toml::de::Error) -> String {
    let message = one_line(e.message());
    match e.span() {
        Some(span) => {
            let (line, column) = line_column(text, span.start);
            format!("line {line}, column {column}: {message}")
        }
        None => message,
    }
}

/// 1-based line and column of byte `offset` in `text`.
pub fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line = before.matches('\n').count() + 1;
    let column = before[before.rfind('\n').map_or(0, |i| i + 1)..]
        .chars()
        .count()
        + 1;
    (line, column)
}

/// `s` with every run of whitespace, line breaks included, as one space.
pub fn flatten(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// `s` on one line, cut to at most 200 characters (messages quote input back).
pub fn one_line(s: &str) -> String {
    let flat = flatten(s);
    if flat.chars().count() <= 200 {
        flat
    } else {
        let cut: String = flat.chars().take(197).collect();
        format!("{cut}...")
    }
}

/// A number as a person writes it: plain between 1e-4 and 1e6, scientific outside
/// (`1e308`, `1e-320`), `NaN`, `inf`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Number(pub f64);

impl fmt::Display for Number {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        let a = x.abs();
        if x.is_finite() && a != 0.0 && !(1e-4..1e6).contains(&a) {
            write!(f, "{x:e}")
        } else {
            write!(f, "{x}")
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_read_as_written() {
        assert_eq!(Number(1e308).to_string(), "1e308");
        assert_eq!(Number(1e-320).to_string(), "1e-320");
        assert_eq!(Number(0.0004).to_string(), "0.0004");
        assert_eq!(Number(12.5).to_string(), "12.5");
        assert_eq!(Number(-1.0).to_string(), "-1");
        assert_eq!(Number(f64::NAN).to_string(), "NaN");
        assert_eq!(Number(2.5e6).to_string(), "2.5e6");
    }

    #[test]
    fn toml_errors_give_line_and_column_but_not_the_line() {
        let long = "x".repeat(100_000);
        let text = format!("a = 1\nb = {long}\n");
        let e = toml::from_str::<toml::Table>(&text).unwrap_err();
        let m = toml_error(&text, &e);
        assert!(m.starts_with("line 2, column 5: "), "{m}");
        assert!(m.len() < 300, "{} bytes", m.len());
    }
}
