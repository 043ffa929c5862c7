//! Named choices: a value a file selects by one of a fixed list of names (a case, a weight
//! model, a balancing scheme, a rolling law, ...). Every such type implements [`Choice`], so
//! one helper in `config` can parse any of them and refuse an unknown name with the list of the
//! allowed ones, and the names a type accepts are the names it reports.

/// A value chosen by name.
pub trait Choice: Sized {
    /// What is being chosen, for messages ("scheme", "weight model").
    const WHAT: &'static str;
    /// Every accepted name, in the order messages list them.
    const NAMES: &'static [&'static str];
    /// The value named `s`, if `s` is one of [`Choice::NAMES`].
    fn parse(s: &str) -> Option<Self>;
    /// The name this value is chosen by (`parse(x.name())` gives `x` back).
    fn name(&self) -> &'static str;
}

/// Implements [`Choice`] for an enum of unit variants from one list of `Variant => "name"`, so
/// the names, the parser and `name()` cannot disagree.
macro_rules! impl_choice {
    ($ty:ty, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $crate::util::choice::Choice for $ty {
            const WHAT: &'static str = $what;
            const NAMES: &'static [&'static str] = &[$($name),+];
            fn parse(s: &str) -> Option<Self> {
                match s {
                    $($name => Some(Self::$variant),)+
                    _ => None,
                }
            }
            fn name(&self) -> &'static str {
                match self {
                    $(Self::$variant => $name,)+
                }
            }
        }
    };
}
pub(crate) use impl_choice;

#[cfg(test)]
mod tests {
    use super::Choice;

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Colour {
        Red,
        Blue,
    }
    impl_choice!(Colour, "colour", { Red => "red", Blue => "blue" });

    #[test]
    fn names_parse_back_to_their_values() {
        assert_eq!(Colour::NAMES, &["red", "blue"]);
        for v in [Colour::Red, Colour::Blue] {
            assert_eq!(Colour::parse(v.name()), Some(v));
        }
        assert_eq!(Colour::parse("green"), None);
        assert_eq!(Colour::WHAT, "colour");
    }
}
