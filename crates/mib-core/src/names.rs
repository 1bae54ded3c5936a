//! One way to name the variants of a choice enum on command lines and in files:
//! [`named_enum!`](crate::named_enum) gives an enum `ALL`, `name()`, `Display` and a `FromStr`
//! that trims the input, ignores ASCII case and accepts aliases, with one wording for the error
//! ("unknown backend \"cuda\" (expected flex or ndarray)") in the error type of the crate that
//! owns the enum.

/// `names` as a person lists them: `a`, `a or b`, `a, b or c`.
pub fn expected(names: &[&str]) -> String {
    match names {
        [] => String::new(),
        [one] => (*one).to_string(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// Names the variants of a fieldless enum:
///
/// ```
/// # #[derive(Debug, Clone, Copy, PartialEq)]
/// # enum Speed { Slow, Fast }
/// mib_core::named_enum! {
///     Speed, "speed", String, |message| message;
///     Slow => "slow" | "s",
///     Fast => "fast",
/// }
/// assert_eq!(Speed::ALL, [Speed::Slow, Speed::Fast]);
/// assert_eq!(Speed::Fast.to_string(), "fast");
/// assert_eq!(" S ".parse::<Speed>(), Ok(Speed::Slow));
/// assert_eq!(
///     "medium".parse::<Speed>(),
///     Err("unknown speed \"medium\" (expected slow or fast)".to_string())
/// );
/// ```
///
/// The arguments: the enum, what one of its values is called in an error, the error type of
/// `FromStr`, a closure from the error's message to that type; then each variant with its name
/// (used by `name()`, `Display`, and first in `ALL`'s order) and any aliases `FromStr` accepts.
#[macro_export]
macro_rules! named_enum {
    (
        $ty:ident, $what:literal, $err_ty:ty, $err:expr;
        $($variant:ident => $name:literal $(| $alias:literal)*),+ $(,)?
    ) => {
        impl $ty {
            /// Every variant, in declaration order.
            pub const ALL: [$ty; <[()]>::len(&[$($crate::named_enum!(@unit $variant)),+])] =
                [$($ty::$variant),+];

            /// The name used on command lines and in files.
            pub fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }

        impl ::core::fmt::Display for $ty {
            fn fmt(&self, f: &mut ::core::fmt::Formatter<'_>) -> ::core::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl ::core::str::FromStr for $ty {
            type Err = $err_ty;

            fn from_str(s: &str) -> ::core::result::Result<Self, Self::Err> {
                let s = s.trim();
                $(
                    if s.eq_ignore_ascii_case($name) $(|| s.eq_ignore_ascii_case($alias))* {
                        return Ok($ty::$variant);
                    }
                )+
                let expected = $crate::names::expected(&[$($name),+]);
                let error: fn(String) -> $err_ty = $err;
                Err(error(format!("unknown {} {:?} (expected {})", $what, s, expected)))
            }
        }
    };
    (@unit $variant:ident) => {
        ()
    };
}

#[cfg(test)]
mod tests {
    use super::expected;

    #[test]
    fn lists_read_as_a_person_writes_them() {
        assert_eq!(expected(&[]), "");
        assert_eq!(expected(&["a"]), "a");
        assert_eq!(expected(&["a", "b"]), "a or b");
        assert_eq!(expected(&["a", "b", "c"]), "a, b or c");
    }
}
