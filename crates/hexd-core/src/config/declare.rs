//! How a config key is declared: once, in [`super::keys`], with its doc, type, default and,
//! where it has them, its unit, range and live parameter name.
//!
//! `config_keys!` turns those declarations into the section structs (fields and docs), their
//! `Default`, and per section the tables the rest of hexd reads: [`SectionDoc`] (the shipped
//! file and the key table of docs/configuration.md, [`super::generate`]), [`NumericKey`]
//! (the ranges [`super::Config::validate`] checks) and [`LiveKey`] (the MAVLink/HTTP
//! parameters of [`crate::params`]). A `macro_rules!` macro is enough: every key is a field of
//! a plain struct, and the tables are constants, so no proc-macro crate is needed.

use super::Config;

/// One key as the shipped file and the documentation show it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyDoc {
    /// The key's name within its section, e.g. `mass_kg`.
    pub name: &'static str,
    /// Its doc comment, one entry per line (each with the leading space `///` leaves).
    pub doc: &'static [&'static str],
    /// Its unit (empty for plain numbers, fractions and non-numeric keys).
    pub unit: &'static str,
    /// Its accepted range, for a numeric key in [`NUMERIC_KEYS`](super::NUMERIC_KEYS).
    pub range: Option<(f64, f64)>,
    /// Its live parameter (index in the MAVLink list, name), when it can be tuned at run time.
    pub live: Option<(usize, &'static str)>,
    /// For an optional key that is unset by default: the TOML value the shipped file shows,
    /// commented out.
    pub example: Option<&'static str>,
}

/// One section (a table such as `[walk]`, or the `[[legs]]` array) and its keys, in order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionDoc {
    /// Its path in the file, e.g. `sim.plant_variation`.
    pub path: &'static str,
    /// An array of tables (`[[legs]]`) rather than one table.
    pub array: bool,
    /// Its struct's doc comment, one entry per line.
    pub doc: &'static [&'static str],
    pub keys: &'static [KeyDoc],
}

impl SectionDoc {
    /// The first paragraph of the section's doc, as one string per line (what the shipped
    /// file puts above the section; the rest is the reasoning the code keeps).
    pub fn summary(&self) -> impl Iterator<Item = &'static str> {
        self.doc
            .iter()
            .map(|l| l.trim())
            .take_while(|l| !l.is_empty())
    }
}

impl KeyDoc {
    /// The doc as one line of text.
    pub fn text(&self) -> String {
        self.doc
            .iter()
            .map(|l| l.trim())
            .collect::<Vec<_>>()
            .join(" ")
            .trim()
            .to_string()
    }

    /// The doc's first sentence, without its full stop (the description of a live parameter).
    pub fn first_sentence(&self) -> String {
        let text = self.text();
        let end = text.find(". ").unwrap_or(text.len());
        text[..end].trim_end_matches('.').to_string()
    }
}

/// One numeric key's accepted range, in one place: [`Config::validate`] refuses values outside
/// it, `config/xrhex.toml` documents it (generated from it), and a test starts the server stack
/// on every key at both ends. The ranges are what a robot of this class could mean; beyond them
/// lie values that crashed or hung `serve` although `check-config` took them (a 1e300 s station
/// expiry, a 2⁶¹-slot command queue, 4e9 drive substeps per plant step).
#[derive(Clone, Copy)]
pub struct NumericKey {
    pub path: &'static str,
    pub min: f64,
    pub max: f64,
    pub get: fn(&Config) -> f64,
    pub set: fn(&mut Config, f64),
    /// The value as its field's type prints it (an integer never goes through `f64`).
    pub show: fn(&Config) -> String,
}

impl NumericKey {
    /// What a lookup of a key that does not exist resolves to: nothing in range, nothing read
    /// or written.
    pub const NONE: NumericKey = NumericKey {
        path: "",
        min: f64::INFINITY,
        max: f64::NEG_INFINITY,
        get: |_| f64::NAN,
        set: |_, _| {},
        show: |_| String::new(),
    };
}

/// A key that is also a live parameter (MAVLink PARAM_*, HTTP `/params`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveKey {
    /// Its place in the parameter list (PARAM_REQUEST_LIST order, `param_index`): fixed, so
    /// a ground station's cached indices stay right when keys are added.
    pub index: usize,
    /// MAVLink-safe name, ≤ 16 characters, e.g. `RS_K_MEAN`.
    pub name: &'static str,
    /// The config key path, e.g. `reactive_stand.k_mean`.
    pub key: &'static str,
}

impl LiveKey {
    const NONE: LiveKey = LiveKey {
        index: usize::MAX,
        name: "",
        key: "",
    };
}

/// A number for a message: integral values up to 2⁵³ without a fraction, others in `{}` form
/// unless very large or very small, which take `{:e}` (`1e300`, not 301 digits).
pub fn fmt_f64(x: f64) -> String {
    let a = x.abs();
    if x.is_finite() && a != 0.0 && !(1e-4..1e16).contains(&a) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// How a config field's number is shown in a message, as typed.
pub trait ShowNumber {
    fn show(&self) -> String;
}

macro_rules! show_integer {
    ($($t:ty),*) => {$(
        impl ShowNumber for $t {
            fn show(&self) -> String {
                self.to_string()
            }
        }
    )*};
}
show_integer!(u8, u16, u32, u64, usize, i8, i16, i32, i64);

impl ShowNumber for f64 {
    fn show(&self) -> String {
        fmt_f64(*self)
    }
}

impl ShowNumber for f32 {
    fn show(&self) -> String {
        fmt_f64(f64::from(*self))
    }
}

/// The number of entries in all `parts`.
pub(crate) const fn total<T>(parts: &[&[T]]) -> usize {
    let mut n = 0;
    let mut i = 0;
    while i < parts.len() {
        n += parts[i].len();
        i += 1;
    }
    n
}

/// `parts` one after the other, as one array (`N` = [`total`]); `fill` is overwritten.
pub(crate) const fn concat<T: Copy, const N: usize>(parts: &[&[T]], fill: T) -> [T; N] {
    let mut out = [fill; N];
    let mut k = 0;
    let mut i = 0;
    while i < parts.len() {
        let mut j = 0;
        while j < parts[i].len() {
            out[k] = parts[i][j];
            k += 1;
            j += 1;
        }
        i += 1;
    }
    assert!(k == N, "concat: N is not the total length");
    out
}

/// The live keys of all `parts` placed at their index: a missing or repeated index fails the
/// build.
pub(crate) const fn live_by_index<const N: usize>(parts: &[&[LiveKey]]) -> [LiveKey; N] {
    let all: [LiveKey; N] = concat(parts, LiveKey::NONE);
    let mut out = [LiveKey::NONE; N];
    let mut i = 0;
    while i < N {
        let k = all[i];
        assert!(k.index < N, "a live parameter index is beyond the list");
        assert!(
            out[k.index].index == usize::MAX,
            "two live parameters share an index"
        );
        out[k.index] = k;
        i += 1;
    }
    out
}

/// `Some(x)` for one token tree, `None` for none.
macro_rules! opt {
    () => {
        None
    };
    ($x:expr) => {
        Some($x)
    };
}

/// The field of `c` a section path and key name reach: `field!(c [sim.plant_variation] x)` is
/// `c.sim.plant_variation.x`.
macro_rules! field {
    ($c:ident [$($p:ident).+] $f:ident) => {
        $c.$($p).+.$f
    };
}

/// `"sim.plant_variation"` for `[sim.plant_variation]`.
macro_rules! path_str {
    ([$p0:ident $(. $p:ident)*]) => {
        concat!(stringify!($p0) $(, ".", stringify!($p))*)
    };
}

/// `"sim.plant_variation.x"` for `[sim.plant_variation] x`.
macro_rules! key_path {
    ([$($p:ident).+] $f:ident) => {
        concat!($(stringify!($p), ".",)+ stringify!($f))
    };
}

/// The key declarations: a sequence of sections,
///
/// ```text
/// /// Section doc (its first paragraph heads the section in the shipped file).
/// table [path.in.file] StructName {
///     /// Key doc.
///     key: Type = default, unit "s", range [min, max], live [index, "NAME"];
///     /// An optional key, unset by default.
///     other: Option<String> = None, example r#""shown commented out""#;
/// }
/// array [legs] LegConfig { /* keys without defaults: the array's default is elsewhere */ }
/// ```
///
/// and after the sections, the tables over all of them: [`SECTIONS`](super::SECTIONS),
/// [`NUMERIC_KEYS`](super::NUMERIC_KEYS) and [`LIVE_KEYS`](super::LIVE_KEYS).
macro_rules! config_keys {
    ($(
        $(#[doc = $sdoc:literal])*
        $kind:ident [$($path:tt)+] $S:ident { $($body:tt)* }
    )*) => {
        $( config_keys!(@$kind [$($path)+] [$($sdoc),*] $S { $($body)* }); )*

        /// Every section, in the order of the shipped file.
        pub static SECTIONS: &[SectionDoc] = &[$($S::SECTION),*];

        const NUMERIC_PARTS: &[&[NumericKey]] = &[$($S::NUMERIC),*];
        /// Every numeric key with a range: all but the per-leg ones (`legs[i].*`, checked
        /// against the body and each other) and `sim.seed` (any u64 is a seed).
        pub static NUMERIC_KEYS: &[NumericKey] =
            &$crate::config::declare::concat::<NumericKey, { $crate::config::declare::total(NUMERIC_PARTS) }>(
                NUMERIC_PARTS,
                NumericKey::NONE,
            );

        const LIVE_PARTS: &[&[LiveKey]] = &[$($S::LIVE),*];
        /// Every live parameter, in the order of its index.
        pub static LIVE_KEYS: &[LiveKey] =
            &$crate::config::declare::live_by_index::<{ $crate::config::declare::total(LIVE_PARTS) }>(
                LIVE_PARTS,
            );
    };

    (@table $path:tt [$($sdoc:literal),*] $S:ident {
        $(
            $(#[doc = $doc:literal])+
            $f:ident : $t:ty = $def:expr
            $(, unit $unit:literal)?
            $(, range [$min:expr, $max:expr])?
            $(, live [$idx:literal, $pname:literal])?
            $(, example $ex:literal)?
            ;
        )*
    }) => {
        $(#[doc = $sdoc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $S {
            $(
                $(#[doc = $doc])+
                $(
                    #[doc = ""]
                    #[doc = concat!(" Unset by default; e.g. `", stringify!($f), " = ", $ex, "`.")]
                    #[serde(skip_serializing_if = "Option::is_none")]
                )?
                pub $f: $t,
            )*
        }

        impl Default for $S {
            fn default() -> Self {
                Self { $( $f: $def, )* }
            }
        }

        impl $S {
            /// This section's keys as the shipped file and the docs show them.
            pub const SECTION: SectionDoc = SectionDoc {
                path: path_str!($path),
                array: false,
                doc: &[$($sdoc),*],
                keys: &[$(
                    KeyDoc {
                        name: stringify!($f),
                        doc: &[$($doc),+],
                        unit: concat!($($unit)?),
                        range: opt!($(($min as f64, $max as f64))?),
                        live: opt!($(($idx, $pname))?),
                        example: opt!($($ex)?),
                    },
                )*],
            };

            /// This section's numeric keys with their ranges.
            pub const NUMERIC: &'static [NumericKey] = &[$($(
                NumericKey {
                    path: key_path!($path $f),
                    min: $min as f64,
                    max: $max as f64,
                    get: |c: &Config| field!(c $path $f) as f64,
                    set: |c: &mut Config, v: f64| {
                        let x = &mut field!(c $path $f);
                        *x = v as _;
                    },
                    show: |c: &Config| ShowNumber::show(&field!(c $path $f)),
                },
            )?)*];

            /// This section's live parameters.
            pub const LIVE: &'static [LiveKey] = &[$($(
                LiveKey { index: $idx, name: $pname, key: key_path!($path $f) },
            )?)*];
        }
    };

    (@array $path:tt [$($sdoc:literal),*] $S:ident {
        $(
            $(#[doc = $doc:literal])+
            $f:ident : $t:ty
            $(, unit $unit:literal)?
            $(, example $ex:literal)?
            ;
        )*
    }) => {
        $(#[doc = $sdoc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct $S {
            $(
                $(#[doc = $doc])+
                $(
                    #[doc = ""]
                    #[doc = concat!(" Unset by default; e.g. `", stringify!($f), " = ", $ex, "`.")]
                    #[serde(default, skip_serializing_if = "Option::is_none")]
                )?
                pub $f: $t,
            )*
        }

        impl $S {
            /// This section's keys as the shipped file and the docs show them.
            pub const SECTION: SectionDoc = SectionDoc {
                path: path_str!($path),
                array: true,
                doc: &[$($sdoc),*],
                keys: &[$(
                    KeyDoc {
                        name: stringify!($f),
                        doc: &[$($doc),+],
                        unit: concat!($($unit)?),
                        range: None,
                        live: None,
                        example: opt!($($ex)?),
                    },
                )*],
            };
            /// Array keys are checked by their own rules, not by a range.
            pub const NUMERIC: &'static [NumericKey] = &[];
            /// Array keys are not live.
            pub const LIVE: &'static [LiveKey] = &[];
        }
    };
}
