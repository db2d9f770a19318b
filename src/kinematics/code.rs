//! Configuration codes: one digit `1..=8` per module, base module first (spec
//! "Configuration codes"). The digit encodes three binary actuator states,
//! `d = 1 + 4*s1 + 2*s2 + s3`; internally a module state is `d - 1` in `0..8`.

use std::fmt;
use std::str::FromStr;

/// Number of discrete states of a three-actuator binary module.
pub const STATES_PER_MODULE: usize = 8;

/// Why a configuration code was rejected.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CodeError {
    #[error("configuration code is empty; expected one digit 1..8 per module")]
    Empty,
    #[error(
        "configuration code {code:?}: character {found:?} at position {position} is not a digit 1..8"
    )]
    BadDigit {
        code: String,
        position: usize,
        found: char,
    },
    #[error("configuration code {code:?} has {found} digits but the model has {expected} modules")]
    WrongLength {
        code: String,
        found: usize,
        expected: usize,
    },
}

/// A manipulator configuration: module states `0..8` (digit minus one), base first.
#[derive(Clone, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "String", into = "String")]
pub struct Code(Vec<u8>);

impl Code {
    /// All modules in one state (`0` = digit 1, `7` = digit 8).
    pub fn uniform(modules: usize, state: u8) -> Self {
        debug_assert!((state as usize) < STATES_PER_MODULE);
        Self(vec![state; modules])
    }

    /// From raw states `0..8`; `None` when one is out of range.
    pub fn from_states(states: Vec<u8>) -> Option<Self> {
        if states.is_empty() || states.iter().any(|&s| s as usize >= STATES_PER_MODULE) {
            return None;
        }
        Some(Self(states))
    }

    /// Parse and check the length against the model's module count.
    pub fn parse_for(text: &str, modules: usize) -> Result<Self, CodeError> {
        let code: Code = text.parse()?;
        if code.len() != modules {
            return Err(CodeError::WrongLength {
                code: text.to_owned(),
                found: code.len(),
                expected: modules,
            });
        }
        Ok(code)
    }

    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// Module states `0..8`, base first.
    pub fn states(&self) -> &[u8] {
        &self.0
    }

    /// State `0..8` of module `index` (0-based).
    pub fn state(&self, index: usize) -> u8 {
        self.0[index]
    }

    pub fn set_state(&mut self, index: usize, state: u8) {
        debug_assert!((state as usize) < STATES_PER_MODULE);
        self.0[index] = state;
    }

    /// Indices of the modules whose state differs between `self` and `other`.
    pub fn changed_modules<'a>(&'a self, other: &'a Code) -> impl Iterator<Item = usize> + 'a {
        self.0
            .iter()
            .zip(&other.0)
            .enumerate()
            .filter(|(_, (a, b))| a != b)
            .map(|(i, _)| i)
    }
}

/// Binary actuator states `(s1, s2, s3)` of a module state `0..8`.
pub fn actuator_bits(state: u8) -> [bool; 3] {
    [state & 4 != 0, state & 2 != 0, state & 1 != 0]
}

impl FromStr for Code {
    type Err = CodeError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if text.is_empty() {
            return Err(CodeError::Empty);
        }
        let mut states = Vec::with_capacity(text.len());
        for (position, found) in text.chars().enumerate() {
            match found.to_digit(10) {
                Some(d @ 1..=8) => states.push((d - 1) as u8),
                _ => {
                    return Err(CodeError::BadDigit {
                        code: text.to_owned(),
                        position: position + 1,
                        found,
                    });
                }
            }
        }
        Ok(Self(states))
    }
}

impl TryFrom<String> for Code {
    type Error = CodeError;
    fn try_from(text: String) -> Result<Self, Self::Error> {
        text.parse()
    }
}

impl From<Code> for String {
    fn from(code: Code) -> Self {
        code.to_string()
    }
}

impl fmt::Display for Code {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for &s in &self.0 {
            write!(f, "{}", s + 1)?;
        }
        Ok(())
    }
}

impl fmt::Debug for Code {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Code({self})")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn digits_round_trip_and_encode_actuators() {
        let code: Code = "4836".parse().unwrap();
        assert_eq!(code.states(), &[3, 7, 2, 5]);
        assert_eq!(code.to_string(), "4836");
        // d = 1 + 4 s1 + 2 s2 + s3: digit 2 extends only the third actuator.
        assert_eq!(actuator_bits(1), [false, false, true]);
        assert_eq!(actuator_bits(2), [false, true, false]);
        assert_eq!(actuator_bits(5), [true, false, true]);
    }

    #[test]
    fn rejects_bad_digits_and_lengths() {
        assert!(matches!(
            "1290".parse::<Code>(),
            Err(CodeError::BadDigit {
                position: 3,
                found: '9',
                ..
            })
        ));
        assert!(matches!(
            "0".parse::<Code>(),
            Err(CodeError::BadDigit { .. })
        ));
        assert!(matches!("".parse::<Code>(), Err(CodeError::Empty)));
        assert!(matches!(
            Code::parse_for("333", 4),
            Err(CodeError::WrongLength {
                found: 3,
                expected: 4,
                ..
            })
        ));
    }
}
