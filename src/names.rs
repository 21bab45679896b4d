//! The spelling of the configuration's enums (`system.kind = "quad-pendulum"`, `--law
//! discrete`, `batch_eval(model="gp")`): one table per enum, written once with `names!`,
//! gives its `name()`, `ALL`, `Display` and `FromStr`. The CLI and Python map these; the
//! domain types do not depend on either.

/// A name that is none of an enum's names.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{given:?} is not one of {expected}")]
pub struct UnknownName {
    pub given: String,
    /// The accepted names, comma-separated.
    pub expected: String,
}

/// `names!(Enum { Variant => "name", … })`: `Enum::ALL` (declaration order), `name()`,
/// `Display` (the name) and `FromStr` (exact name, else [`UnknownName`]). The names must equal
/// the serde spelling (`rename_all = "kebab-case"`); `tests::names_are_serdes` checks each.
macro_rules! names {
    ($ty:ident { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $ty {
            /// Every variant, in declaration order.
            pub const ALL: &'static [$ty] = &[$($ty::$variant),+];

            /// The name configs, flags and Python use.
            pub fn name(self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }

        impl std::str::FromStr for $ty {
            type Err = $crate::names::UnknownName;

            fn from_str(s: &str) -> Result<Self, Self::Err> {
                Self::ALL.iter().copied().find(|v| v.name() == s).ok_or_else(|| $crate::names::UnknownName {
                    given: s.to_string(),
                    expected: Self::ALL.iter().map(|v| v.name()).collect::<Vec<_>>().join(", "),
                })
            }
        }
    };
}
pub(crate) use names;

#[cfg(test)]
mod tests {
    use crate::config::{Backend, ModelKind, SystemKind};
    use crate::control::{ClipMode, LawKind, PdReference};

    fn check<T>(all: &[T])
    where
        T: Copy + std::fmt::Display + std::str::FromStr + serde::Serialize + PartialEq + std::fmt::Debug,
        <T as std::str::FromStr>::Err: std::fmt::Debug,
    {
        for &v in all {
            let serde = serde_json::to_value(v).unwrap();
            assert_eq!(serde.as_str(), Some(v.to_string().as_str()), "{v:?}");
            assert_eq!(v.to_string().parse::<T>().unwrap(), v);
        }
    }

    #[test]
    fn names_are_serdes() {
        check(SystemKind::ALL);
        check(ModelKind::ALL);
        check(Backend::ALL);
        check(LawKind::ALL);
        check(PdReference::ALL);
        check(ClipMode::ALL);
        let e = "quad".parse::<SystemKind>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "\"quad\" is not one of linear, pendulum, double-pendulum, quad-pendulum, chain, panda, ur5, urdf"
        );
    }
}
