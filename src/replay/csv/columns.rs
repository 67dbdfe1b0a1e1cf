//! `--columns`: which header of a foreign CSV log holds which of our quantities, and in
//! which unit (`time=t_ms:ms,position=x:mm,pressure=pl:bar,spool=ve:V,command=u:V`).

use std::fmt;

/// One of the quantities a replay reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// The sample's time.
    Time,
    /// The measured piston position `y`.
    Position,
    /// The measured load pressure `P_L`.
    Pressure,
    /// The measured spool signal `v_e`.
    Spool,
    /// The command the rig applied during the period that follows the sample.
    Command,
    /// The position reference `y_d` (optional; without it the config's reference).
    Reference,
}

/// Every quantity, in the order `--columns` documents them.
pub const QUANTITIES: [Quantity; 6] = [
    Quantity::Time,
    Quantity::Position,
    Quantity::Pressure,
    Quantity::Spool,
    Quantity::Command,
    Quantity::Reference,
];

impl Quantity {
    /// The name `--columns` uses.
    pub fn key(self) -> &'static str {
        match self {
            Quantity::Time => "time",
            Quantity::Position => "position",
            Quantity::Pressure => "pressure",
            Quantity::Spool => "spool",
            Quantity::Command => "command",
            Quantity::Reference => "reference",
        }
    }

    /// The units accepted, each with its conversion to SI.
    pub fn units(self) -> &'static [(&'static str, Scale)] {
        match self {
            Quantity::Time => &[
                ("s", Scale::Mul(1.0)),
                ("ms", Scale::Div(1e3)),
                ("us", Scale::Div(1e6)),
                ("ns", Scale::Div(1e9)),
            ],
            Quantity::Position | Quantity::Reference => &[
                ("m", Scale::Mul(1.0)),
                ("mm", Scale::Div(1e3)),
                ("um", Scale::Div(1e6)),
            ],
            Quantity::Pressure => &[
                ("Pa", Scale::Mul(1.0)),
                ("kPa", Scale::Mul(1e3)),
                ("bar", Scale::Mul(1e5)),
                ("MPa", Scale::Mul(1e6)),
                // 1 lbf/in² = 4.4482216152605 N / 0.00064516 m² (exact definitions).
                ("psi", Scale::Mul(4.448_221_615_260_5 / 0.000_645_16)),
            ],
            Quantity::Spool | Quantity::Command => {
                &[("V", Scale::Mul(1.0)), ("mV", Scale::Div(1e3))]
            }
        }
    }

    /// Whether `--columns` must name it.
    pub fn required(self) -> bool {
        self != Quantity::Reference
    }

    fn from_key(s: &str) -> Option<Self> {
        QUANTITIES.into_iter().find(|q| q.key() == s)
    }
}

/// A unit's conversion to SI. Decimal prefixes that shrink divide by an exact power of ten
/// (`1e3`, `1e6`, `1e9` are exact doubles, `1e-3` is not), so the conversion rounds once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scale {
    /// SI = value × factor.
    Mul(f64),
    /// SI = value ÷ divisor.
    Div(f64),
}

impl Scale {
    /// `x` in SI.
    #[inline]
    pub fn to_si(self, x: f64) -> f64 {
        match self {
            Scale::Mul(f) => x * f,
            Scale::Div(d) => x / d,
        }
    }
}

/// Where one quantity is in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct Column {
    /// The header name.
    pub header: String,
    /// The unit as given.
    pub unit: &'static str,
    /// Its conversion to SI.
    pub scale: Scale,
}

/// The parsed `--columns`.
#[derive(Clone, Debug, PartialEq)]
pub struct ColumnSpec {
    /// One entry per quantity of [`QUANTITIES`] (`None`: not given; only the reference may be
    /// missing).
    pub columns: [Option<Column>; 6],
}

/// Why a `--columns` argument is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ColumnSpecError {
    /// An item is not `quantity=header:unit`.
    #[error("`{0}` is not `quantity=header:unit` (e.g. `position=x:mm`)")]
    Item(String),
    /// An unknown quantity.
    #[error("unknown quantity `{0}` (time, position, pressure, spool, command, reference)")]
    Quantity(String),
    /// A unit the quantity does not take.
    #[error("`{quantity}` takes the units {allowed}, not `{unit}`")]
    Unit {
        /// The quantity.
        quantity: &'static str,
        /// The unit given.
        unit: String,
        /// The units it takes.
        allowed: String,
    },
    /// A quantity given twice.
    #[error("`{0}` is given twice")]
    Twice(&'static str),
    /// Two quantities from one header.
    #[error("header `{0}` is given for two quantities")]
    SameHeader(String),
    /// A required quantity missing.
    #[error("`{0}` is missing (time, position, pressure, spool and command are required)")]
    Missing(&'static str),
}

impl ColumnSpec {
    /// Parse `quantity=header:unit,…`. The header may hold any character but `,` and `=`;
    /// the unit follows its last `:`.
    pub fn parse(s: &str) -> Result<Self, ColumnSpecError> {
        let mut columns: [Option<Column>; 6] = Default::default();
        for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
            let bad = || ColumnSpecError::Item(item.to_string());
            let (key, rest) = item.split_once('=').ok_or_else(bad)?;
            let (header, unit) = rest.rsplit_once(':').ok_or_else(bad)?;
            let (key, header, unit) = (key.trim(), header.trim(), unit.trim());
            if header.is_empty() || unit.is_empty() || header.contains('=') {
                return Err(bad());
            }
            let q = Quantity::from_key(key)
                .ok_or_else(|| ColumnSpecError::Quantity(key.to_string()))?;
            let &(unit, scale) = q.units().iter().find(|(u, _)| *u == unit).ok_or_else(|| {
                ColumnSpecError::Unit {
                    quantity: q.key(),
                    unit: unit.to_string(),
                    allowed: q
                        .units()
                        .iter()
                        .map(|(u, _)| *u)
                        .collect::<Vec<_>>()
                        .join("|"),
                }
            })?;
            if columns.iter().flatten().any(|c| c.header == header) {
                return Err(ColumnSpecError::SameHeader(header.to_string()));
            }
            let slot = &mut columns[q as usize];
            if slot.is_some() {
                return Err(ColumnSpecError::Twice(q.key()));
            }
            *slot = Some(Column {
                header: header.to_string(),
                unit,
                scale,
            });
        }
        if let Some(q) = QUANTITIES
            .into_iter()
            .find(|q| q.required() && columns[*q as usize].is_none())
        {
            return Err(ColumnSpecError::Missing(q.key()));
        }
        Ok(Self { columns })
    }

    /// The column of `q`, if given.
    pub fn get(&self, q: Quantity) -> Option<&Column> {
        self.columns[q as usize].as_ref()
    }
}

impl fmt::Display for ColumnSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for q in QUANTITIES {
            if let Some(c) = self.get(q) {
                if !first {
                    f.write_str(",")?;
                }
                first = false;
                write!(f, "{}={}:{}", q.key(), c.header, c.unit)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SPEC: &str = "time=t_ms:ms,position=x:mm,pressure=pl:bar,spool=ve:mV,command=u:V";

    #[test]
    fn a_spec_parses_and_prints_back() {
        let s = ColumnSpec::parse(SPEC).unwrap();
        assert_eq!(s.to_string(), SPEC);
        assert_eq!(s.get(Quantity::Position).unwrap().header, "x");
        assert!(s.get(Quantity::Reference).is_none());
        let p = s.get(Quantity::Pressure).unwrap().scale;
        assert_eq!(p.to_si(2.5), 2.5e5);
        assert_eq!(Scale::Div(1e3).to_si(12.0), 0.012);
        let with_ref = ColumnSpec::parse(&format!("{SPEC},reference=r 1:um")).unwrap();
        assert_eq!(with_ref.get(Quantity::Reference).unwrap().header, "r 1");
        let psi = ColumnSpec::parse(&SPEC.replace(":bar", ":psi")).unwrap();
        let pa = psi.get(Quantity::Pressure).unwrap().scale.to_si(1.0);
        assert!((pa - 6_894.757_293_168).abs() < 1e-6, "{pa}");
    }

    #[test]
    fn bad_specs_say_why() {
        let cases = [
            ("time=t:ms", "`position` is missing"),
            (
                &SPEC.replace("x:mm", "x:cm"),
                "`position` takes the units m|mm|um, not `cm`",
            ),
            (&SPEC.replace("time=", "clock="), "unknown quantity `clock`"),
            (&format!("{SPEC},time=t2:s"), "`time` is given twice"),
            (
                &SPEC.replace("ve:mV", "x:mV"),
                "header `x` is given for two",
            ),
            (&SPEC.replace("u:V", "u"), "`command=u` is not"),
        ];
        for (spec, want) in cases {
            let e = ColumnSpec::parse(spec).unwrap_err().to_string();
            assert!(e.contains(want), "{spec}: {e}");
        }
    }
}
