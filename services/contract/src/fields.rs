//! Every recorded message as a flat list of named, typed fields ([`Fields`]), so a
//! recording is self-describing (its header lists every stream's fields and kinds), exports
//! need no Rust types, a divergence names its field, and a fault injector can set a field by
//! name ([`Fields::set_value`]).
//!
//! Each message type states its fields once, right after its struct, with `fields!`:
//!
//! ```ignore
//! fields!(RigState {
//!     stamp: stamp,                 // the columns `seq`, `t_ns`
//!     column_angle_rad: f64,        // one column, named as the field
//!     grip_level: u8,
//!     reserved: skip,               // not recorded (padding)
//!     gamma: [f64; 0 1],            // `gamma[0]`, `gamma[1]`
//!     steering: counters,           // `steering.ok` .. `steering.undecodable`
//! });
//! ```
//!
//! Every field of the struct must be listed, in struct order (the list destructures the
//! struct: a field added to it and not here does not compile), and an array's indices must
//! be `0 1 .. len-1` (checked at compile time). The column names are built from the field
//! names (`stringify!`), so a column is always named as its field.
//!
//! Floats are carried as their IEEE-754 bits: a value read back is bit-identical to the one
//! recorded (NaN payloads and signed zeros included).

use serde::{Deserialize, Serialize};

/// The type of one field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Kind {
    /// `u64`.
    U64,
    /// `i64`.
    I64,
    /// `u32`.
    U32,
    /// `u8`.
    U8,
    /// `bool`.
    Bool,
    /// `f64`.
    F64,
}

impl Kind {
    /// A short name (`u64`, `f64`, ...), as in docs/data.md and the MCAP schemas.
    pub fn name(self) -> &'static str {
        match self {
            Kind::U64 => "u64",
            Kind::I64 => "i64",
            Kind::U32 => "u32",
            Kind::U8 => "u8",
            Kind::Bool => "bool",
            Kind::F64 => "f64",
        }
    }
}

/// One field's value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Value {
    /// `u64`.
    U64(u64),
    /// `i64`.
    I64(i64),
    /// `u32`.
    U32(u32),
    /// `u8`.
    U8(u8),
    /// `bool`.
    Bool(bool),
    /// `f64`, as its bits.
    F64(u64),
}

impl Value {
    /// Its kind.
    pub fn kind(self) -> Kind {
        match self {
            Value::U64(_) => Kind::U64,
            Value::I64(_) => Kind::I64,
            Value::U32(_) => Kind::U32,
            Value::U8(_) => Kind::U8,
            Value::Bool(_) => Kind::Bool,
            Value::F64(_) => Kind::F64,
        }
    }

    /// Bit-exact equality (for floats: the same bits, so NaN equals the same NaN).
    pub fn bits_eq(self, other: Value) -> bool {
        self == other
    }

    /// The value as a number (u64 beyond 2^53 and floats' NaN as f64 can lose precision:
    /// for plots only).
    pub fn as_f64(self) -> f64 {
        match self {
            Value::U64(v) => v as f64,
            Value::I64(v) => v as f64,
            Value::U32(v) => f64::from(v),
            Value::U8(v) => f64::from(v),
            Value::Bool(v) => f64::from(u8::from(v)),
            Value::F64(b) => f64::from_bits(b),
        }
    }

    /// The value as CSV text: integers in decimal, booleans as 0/1, floats in Rust's
    /// shortest round-trip form (parsing it gives the same bits; NaN/inf as `NaN`, `inf`).
    pub fn write_csv(self, out: &mut String) {
        use std::fmt::Write as _;
        let _ = match self {
            Value::U64(v) => write!(out, "{v}"),
            Value::I64(v) => write!(out, "{v}"),
            Value::U32(v) => write!(out, "{v}"),
            Value::U8(v) => write!(out, "{v}"),
            Value::Bool(v) => write!(out, "{}", u8::from(v)),
            Value::F64(b) => write!(out, "{}", f64::from_bits(b)),
        };
    }
}

/// Conversion of a field to and from a [`Value`].
pub trait FieldValue: Sized {
    /// The kind.
    const KIND: Kind;
    /// To a value.
    fn to_value(&self) -> Value;
    /// From a value of the right kind.
    fn from_value(v: Value) -> Option<Self>;
}

macro_rules! field_value {
    ($t:ty, $k:ident, |$x:ident| $to:expr, |$y:ident| $from:expr) => {
        impl FieldValue for $t {
            const KIND: Kind = Kind::$k;
            fn to_value(&self) -> Value {
                let $x = *self;
                Value::$k($to)
            }
            fn from_value(v: Value) -> Option<Self> {
                match v {
                    Value::$k($y) => Some($from),
                    _ => None,
                }
            }
        }
    };
}

field_value!(u64, U64, |x| x, |y| y);
field_value!(i64, I64, |x| x, |y| y);
field_value!(u32, U32, |x| x, |y| y);
field_value!(u8, U8, |x| x, |y| y);
field_value!(bool, Bool, |x| x, |y| y);
field_value!(f64, F64, |x| x.to_bits(), |y| f64::from_bits(y));

/// A message recorded field by field (`fields!` implements it).
pub trait Fields: Sized + Copy + Default {
    /// The message type's name (`RigState`).
    const TYPE_NAME: &'static str;
    /// Every field's name (dotted for nested fields, `gamma[0]` for array elements) and
    /// kind, in recording order.
    fn schema() -> Vec<(&'static str, Kind)>;
    /// Appends every field's value, in [`Fields::schema`] order.
    fn values(&self, out: &mut Vec<Value>);
    /// The message from values in schema order (fields not recorded, the padding, are
    /// zero); `Err(i)`: value `i` is missing or of the wrong kind.
    fn from_values(values: &[Value]) -> Result<Self, usize>;
    /// Sets the field of the [`Fields::schema`] name `name` to `v`, in place: every other
    /// byte of the message (the padding too) stays as it is. `false`: no such field, or `v`
    /// is of another kind (nothing changed).
    fn set_value(&mut self, name: &str, v: Value) -> bool;
}

/// [`Fields::from_values`]'s step: value `*i` as `T`, then the next.
#[doc(hidden)]
pub fn take<T: FieldValue>(values: &[Value], i: &mut usize) -> Result<T, usize> {
    let r = values.get(*i).copied().and_then(T::from_value).ok_or(*i);
    *i += 1;
    r
}

/// [`Fields::set_value`]'s step: `*place = v` if `v` is of `T`'s kind.
#[doc(hidden)]
pub fn put<T: FieldValue>(place: &mut T, v: Value) -> bool {
    match T::from_value(v) {
        Some(x) => {
            *place = x;
            true
        }
        None => false,
    }
}

/// Implements [`Fields`] for a message struct from the list of its fields (see the module
/// documentation for the shapes: `stamp`, `skip`, `counters`, `[T; 0 1 ..]`, a scalar type).
macro_rules! fields {
    ($ty:ident { $($f:ident : $shape:tt),* $(,)? }) => {
        impl $crate::fields::Fields for $ty {
            const TYPE_NAME: &'static str = stringify!($ty);
            #[allow(clippy::vec_init_then_push)]
            fn schema() -> Vec<(&'static str, $crate::fields::Kind)> {
                let mut out = Vec::new();
                $(fields!(@schema out $f $shape);)*
                out
            }
            fn values(&self, out: &mut Vec<$crate::fields::Value>) {
                // Every field of the struct is listed (a new one does not compile).
                let $ty { $($f: _),* } = self;
                $(fields!(@values self out $f $shape);)*
            }
            fn from_values(values: &[$crate::fields::Value]) -> Result<Self, usize> {
                let mut msg = Self::default();
                let mut i = 0usize;
                $(fields!(@from msg values i $f $shape);)*
                let _ = i;
                Ok(msg)
            }
            fn set_value(&mut self, name: &str, v: $crate::fields::Value) -> bool {
                $(fields!(@set self name v $f $shape);)*
                let _ = (name, v);
                false
            }
        }
    };

    // The stamp: `seq`, `t_ns`, without a prefix.
    (@schema $o:ident $f:ident stamp) => {
        fields!(@schema $o $f { seq t_ns } bare);
    };
    (@values $s:ident $o:ident $f:ident stamp) => {
        let $crate::stamp::Stamp { seq: _, t_ns: _ } = &$s.$f;
        fields!(@values $s $o $f { seq t_ns });
    };
    (@from $m:ident $v:ident $i:ident $f:ident stamp) => {
        fields!(@from $m $v $i $f { seq t_ns });
    };
    (@set $s:ident $n:ident $v:ident $f:ident stamp) => {
        fields!(@set $s $n $v $f { seq t_ns } bare);
    };

    // A `StreamCounters`: `name.ok` .. `name.undecodable`.
    (@schema $o:ident $f:ident counters) => {
        fields!(@schema $o $f { ok lost repeated corrupt wrong_sequence undecodable } dotted);
    };
    (@values $s:ident $o:ident $f:ident counters) => {
        let $crate::messages::StreamCounters {
            ok: _, lost: _, repeated: _, corrupt: _, wrong_sequence: _, undecodable: _,
        } = &$s.$f;
        fields!(@values $s $o $f { ok lost repeated corrupt wrong_sequence undecodable });
    };
    (@from $m:ident $v:ident $i:ident $f:ident counters) => {
        fields!(@from $m $v $i $f { ok lost repeated corrupt wrong_sequence undecodable });
    };
    (@set $s:ident $n:ident $v:ident $f:ident counters) => {
        fields!(@set $s $n $v $f { ok lost repeated corrupt wrong_sequence undecodable } dotted);
    };

    // `u64` sub-fields (of the stamp, of the counters): named `g` (bare) or `f.g` (dotted).
    (@schema $o:ident $f:ident { $($g:ident)* } bare) => {
        $($o.push((stringify!($g), $crate::fields::Kind::U64));)*
    };
    (@schema $o:ident $f:ident { $($g:ident)* } dotted) => {
        $($o.push((concat!(stringify!($f), ".", stringify!($g)), $crate::fields::Kind::U64));)*
    };
    (@values $s:ident $o:ident $f:ident { $($g:ident)* }) => {
        $($o.push($crate::fields::Value::U64($s.$f.$g));)*
    };
    (@from $m:ident $v:ident $i:ident $f:ident { $($g:ident)* }) => {
        $($m.$f.$g = $crate::fields::take::<u64>($v, &mut $i)?;)*
    };
    (@set $s:ident $n:ident $v:ident $f:ident { $($g:ident)* } bare) => {
        $(if $n == stringify!($g) {
            return $crate::fields::put::<u64>(&mut $s.$f.$g, $v);
        })*
    };
    (@set $s:ident $n:ident $v:ident $f:ident { $($g:ident)* } dotted) => {
        $(if $n == concat!(stringify!($f), ".", stringify!($g)) {
            return $crate::fields::put::<u64>(&mut $s.$f.$g, $v);
        })*
    };

    // Not recorded (the padding).
    (@schema $o:ident $f:ident skip) => {};
    (@values $s:ident $o:ident $f:ident skip) => {};
    (@from $m:ident $v:ident $i:ident $f:ident skip) => {};
    (@set $s:ident $n:ident $v:ident $f:ident skip) => {};

    // An array, element by element: `name[0]`, `name[1]`, ...
    (@schema $o:ident $f:ident [$t:ty; $($k:literal)*]) => {
        $($o.push((concat!(stringify!($f), "[", $k, "]"), <$t as $crate::fields::FieldValue>::KIND));)*
    };
    (@values $s:ident $o:ident $f:ident [$t:ty; $($k:literal)*]) => {
        // The indices are 0, 1, .. and every element is listed.
        const _: () = {
            let k: &[usize] = &[$($k),*];
            let mut j = 0;
            while j < k.len() {
                assert!(k[j] == j, "array indices must be 0 1 2 ..");
                j += 1;
            }
        };
        let _: &[$t; { [$($k),*].len() }] = &$s.$f;
        $($o.push($crate::fields::FieldValue::to_value(&$s.$f[$k]));)*
    };
    (@from $m:ident $v:ident $i:ident $f:ident [$t:ty; $($k:literal)*]) => {
        $($m.$f[$k] = $crate::fields::take($v, &mut $i)?;)*
    };
    (@set $s:ident $n:ident $v:ident $f:ident [$t:ty; $($k:literal)*]) => {
        $(if $n == concat!(stringify!($f), "[", $k, "]") {
            return $crate::fields::put(&mut $s.$f[$k], $v);
        })*
    };

    // One scalar field.
    (@schema $o:ident $f:ident $t:ty) => {
        $o.push((stringify!($f), <$t as $crate::fields::FieldValue>::KIND));
    };
    (@values $s:ident $o:ident $f:ident $t:ty) => {
        $o.push(<$t as $crate::fields::FieldValue>::to_value(&$s.$f));
    };
    (@from $m:ident $v:ident $i:ident $f:ident $t:ty) => {
        $m.$f = $crate::fields::take::<$t>($v, &mut $i)?;
    };
    (@set $s:ident $n:ident $v:ident $f:ident $t:ty) => {
        if $n == stringify!($f) {
            return $crate::fields::put::<$t>(&mut $s.$f, $v);
        }
    };
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::messages::*;

    /// Every field of `T` can be set by its schema name, lands at its place in
    /// [`Fields::values`] and changes nothing else; a value of another kind changes nothing.
    fn every_field_is_set_in_place<T: Fields>() {
        let schema = T::schema();
        for (j, (name, kind)) in schema.iter().enumerate() {
            let v = match kind {
                Kind::U64 => Value::U64(0x0123_4567_89ab_cdef),
                Kind::I64 => Value::I64(-7),
                Kind::U32 => Value::U32(9),
                Kind::U8 => Value::U8(0xa5),
                Kind::Bool => Value::Bool(true),
                Kind::F64 => Value::F64(0x7ff8_0000_dead_beef),
            };
            let mut m = T::default();
            assert!(m.set_value(name, v), "{}.{name}", T::TYPE_NAME);
            let mut values = Vec::new();
            m.values(&mut values);
            let mut want = Vec::new();
            T::default().values(&mut want);
            want[j] = v;
            assert_eq!(values, want, "{}.{name}", T::TYPE_NAME);
            let other = if *kind == Kind::Bool {
                Value::U8(1)
            } else {
                Value::Bool(true)
            };
            let mut m = T::default();
            assert!(!m.set_value(name, other), "{}.{name}", T::TYPE_NAME);
            let mut values = Vec::new();
            m.values(&mut values);
            let mut untouched = Vec::new();
            T::default().values(&mut untouched);
            assert_eq!(values, untouched, "{}.{name}", T::TYPE_NAME);
        }
        let mut m = T::default();
        assert!(!m.set_value("no_such_field", Value::U64(1)));
        assert!(!m.set_value("reserved", Value::U64(1)));
        let mut values = Vec::new();
        m.values(&mut values);
        let mut untouched = Vec::new();
        T::default().values(&mut untouched);
        assert_eq!(values, untouched);
    }

    struct SetInPlace(usize);
    impl crate::topics::StreamVisitor for SetInPlace {
        fn visit<T: crate::topics::Recorded>(&mut self) {
            every_field_is_set_in_place::<T>();
            self.0 += 1;
        }
    }

    #[test]
    fn every_field_of_every_recorded_message_is_set_by_name_in_place() {
        let mut v = SetInPlace(0);
        crate::topics::for_each_stream(&mut v);
        assert_eq!(v.0, crate::topics::StreamId::ALL.len());
    }

    #[test]
    fn setting_a_field_keeps_the_padding_and_the_fields_not_recorded() {
        let mut s = SensorSample {
            reserved: [1, 2, 3, 4],
            grip_force_n: 3.0,
            ..SensorSample::default()
        };
        assert!(s.set_value("column_angle_rad", Value::F64((-0.0f64).to_bits())));
        assert_eq!(s.column_angle_rad.to_bits(), (-0.0f64).to_bits());
        assert_eq!((s.reserved, s.grip_force_n), ([1, 2, 3, 4], 3.0));
        assert!(s.set_value("steering.lost", Value::U64(5)));
        assert_eq!(s.steering.lost, 5);
        let mut c = ImpedanceCommand::default();
        assert!(c.set_value("gamma[1]", Value::F64(2.5f64.to_bits())));
        assert_eq!(c.gamma, [0.0, 2.5]);
        let mut st = SafetyState {
            node_nmt_state: 5,
            ..SafetyState::default()
        };
        assert!(!st.set_value("node_nmt_state", Value::U8(4)));
        assert!(st.set_value("seq", Value::U64(3)));
        assert_eq!((st.node_nmt_state, st.stamp.seq), (5, 3));
    }
}
