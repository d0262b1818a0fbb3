//! The one shape of "this setting has a bad value", shared by every crate of the workspace.
//!
//! A [`FieldError`] names the field (as a dotted [`FieldPath`], e.g. `ekf.q_speed`), carries the rejected
//! value and says what the value must be. It holds only `&'static str` and an `f64`, so `no_std` code
//! can return it without allocating; each layer that nests a component's settings prefixes its own
//! section with [`FieldError::within`]. The checks every constructor needs ([`positive`],
//! [`non_negative`], [`check`]) live here too.

use crate::Real;
use core::fmt;

/// Most sections a [`FieldPath`] holds (the field itself included); deeper nesting keeps the outermost.
pub const MAX_DEPTH: usize = 4;

/// The dotted name of a setting, outermost section first, e.g. `foc` · `current_d.ki`.
///
/// It compares equal to its dotted text, so tests and callers can write `e.field == "ekf.q_speed"`.
///
/// ```
/// use pmsm_model::FieldPath;
/// let p = FieldPath::new("q_speed").within("ekf");
/// assert_eq!(p, "ekf.q_speed");
/// assert_eq!(p.to_string(), "ekf.q_speed");
/// assert_eq!(p.name(), "q_speed");
/// ```
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct FieldPath {
    segments: [&'static str; MAX_DEPTH],
    len: u8,
}

impl FieldPath {
    /// A path of one segment (which may itself contain dots, as in `current_d.ki`).
    pub const fn new(name: &'static str) -> Self {
        let mut segments = [""; MAX_DEPTH];
        segments[0] = name;
        Self { segments, len: 1 }
    }

    /// The same path inside `section`: `section.<path>`. When the path is already [`MAX_DEPTH`] deep its
    /// innermost segment is dropped, so the outermost sections (the ones a user wrote) are kept.
    #[must_use]
    pub fn within(self, section: &'static str) -> Self {
        let mut segments = [""; MAX_DEPTH];
        segments[0] = section;
        let keep = usize::from(self.len).min(MAX_DEPTH - 1);
        segments[1..=keep].copy_from_slice(&self.segments[..keep]);
        Self { segments, len: keep as u8 + 1 }
    }

    /// The segments, outermost first.
    pub fn segments(&self) -> &[&'static str] {
        &self.segments[..usize::from(self.len)]
    }

    /// The innermost segment: the field's own name in the struct that holds it.
    pub fn name(&self) -> &'static str {
        self.segments[usize::from(self.len) - 1]
    }

    /// Whether the dotted text of the path equals `text`.
    fn equals(&self, text: &str) -> bool {
        let mut rest = text;
        for (k, s) in self.segments().iter().enumerate() {
            if k > 0 {
                match rest.strip_prefix('.') {
                    Some(r) => rest = r,
                    None => return false,
                }
            }
            match rest.strip_prefix(s) {
                Some(r) => rest = r,
                None => return false,
            }
        }
        rest.is_empty()
    }
}

impl fmt::Display for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, s) in self.segments().iter().enumerate() {
            if k > 0 {
                f.write_str(".")?;
            }
            f.write_str(s)?;
        }
        Ok(())
    }
}

impl fmt::Debug for FieldPath {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "\"{self}\"")
    }
}

impl PartialEq<str> for FieldPath {
    fn eq(&self, other: &str) -> bool {
        self.equals(other)
    }
}

impl PartialEq<&str> for FieldPath {
    fn eq(&self, other: &&str) -> bool {
        self.equals(other)
    }
}

impl PartialEq<FieldPath> for &str {
    fn eq(&self, other: &FieldPath) -> bool {
        other.equals(self)
    }
}

/// A setting was rejected: which one, the value given, and what it must be.
///
/// ```
/// use pmsm_model::FieldError;
/// let e = FieldError::new("ki", -1.0, "finite and >= 0").within("current_d").within("foc");
/// assert_eq!(e.field, "foc.current_d.ki");
/// assert_eq!(e.to_string(), "invalid setting `foc.current_d.ki` = -1: expected finite and >= 0");
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FieldError {
    /// The field, with the sections that hold it.
    pub field: FieldPath,
    /// The value given (as `f64`; integers and counts are converted).
    pub value: f64,
    /// What the value must satisfy.
    pub expected: &'static str,
}

impl FieldError {
    /// An error for `field` with `value`, which should have been `expected`.
    pub const fn new(field: &'static str, value: f64, expected: &'static str) -> Self {
        Self { field: FieldPath::new(field), value, expected }
    }

    /// The same error with `section.` put before the field name.
    #[must_use]
    pub fn within(mut self, section: &'static str) -> Self {
        self.field = self.field.within(section);
        self
    }
}

impl fmt::Display for FieldError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "invalid setting `{}` = {}: expected {}", self.field, self.value, self.expected)
    }
}

impl core::error::Error for FieldError {}

/// `value` if it is finite and satisfies `ok`, else a [`FieldError`] for `field` saying `expected`.
///
/// ```
/// let e = pmsm_model::error::check("gain", f64::NAN, |g| g != 0.0, "finite and != 0").unwrap_err();
/// assert_eq!(e.field, "gain");
/// ```
///
/// # Errors
/// The [`FieldError`] when `value` is not finite or `ok(value)` is false.
#[inline]
pub fn check<T: Real>(
    field: &'static str,
    value: T,
    ok: impl FnOnce(T) -> bool,
    expected: &'static str,
) -> Result<T, FieldError> {
    if value.is_finite() && ok(value) {
        Ok(value)
    } else {
        Err(FieldError::new(field, value.to_f64(), expected))
    }
}

/// `value` if it is finite and strictly positive.
///
/// # Errors
/// A [`FieldError`] for `field` otherwise.
#[inline]
pub fn positive<T: Real>(field: &'static str, value: T) -> Result<T, FieldError> {
    check(field, value, |v| v > T::zero(), "finite and > 0")
}

/// `value` if it is finite and not negative.
///
/// # Errors
/// A [`FieldError`] for `field` otherwise.
#[inline]
pub fn non_negative<T: Real>(field: &'static str, value: T) -> Result<T, FieldError> {
    check(field, value, |v| v >= T::zero(), "finite and >= 0")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_compare_with_their_dotted_text_only() {
        let p = FieldPath::new("current_d.ki").within("foc");
        assert_eq!(p, "foc.current_d.ki");
        assert!(p != "foc.current_d");
        assert!(p != "foc.current_d.kix");
        assert!(p != "focx.current_d.ki");
        assert!(p != "foc");
    }

    #[test]
    fn nesting_beyond_the_depth_keeps_the_outer_sections() {
        let p = FieldPath::new("a").within("b").within("c").within("d").within("e");
        assert_eq!(p, "e.d.c.b");
    }
}
