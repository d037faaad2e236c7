//! A fault kind a plan may hold several times (one per spool, or several windows): a small
//! fixed-capacity list, `Copy` so that `FaultPlan` stays `Copy`, written as a table or an array.

use std::fmt;
use std::marker::PhantomData;
use std::ops::Deref;

use serde::de::{self, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// Most entries of one kind a plan holds: two spools with two windows each.
pub const MAX_ENTRIES: usize = 4;

/// A fault kind that may repeat, named as in the TOML for errors.
pub trait PlanEntry: Copy + Default {
    /// Dotted path of the field in a plan, e.g. `faults.stuck_lvdt`.
    const FIELD: &'static str;
}

/// Up to [`MAX_ENTRIES`] entries of one fault kind, in the plan's order.
///
/// TOML: absent (none), one table (`[faults.stuck_lvdt]`, as plans written before lists) or an
/// array of tables (`[[faults.stuck_lvdt]]`); one entry is written back as a table, so a plan
/// of one entry reads and writes as it always did.
#[derive(Clone, Copy)]
pub struct FaultEntries<T> {
    len: u8,
    // unused slots stay default: they are never read
    items: [T; MAX_ENTRIES],
}

impl<T: PlanEntry> FaultEntries<T> {
    /// No entry.
    pub fn new() -> Self {
        Self {
            len: 0,
            items: [T::default(); MAX_ENTRIES],
        }
    }

    /// Up to [`MAX_ENTRIES`] entries; more: `None`.
    pub fn from_slice(entries: &[T]) -> Option<Self> {
        let mut list = Self::new();
        for &e in entries {
            list.push(e).ok()?;
        }
        Some(list)
    }

    /// Appends `entry`; full: gives it back.
    pub fn push(&mut self, entry: T) -> Result<(), T> {
        let slot = self.items.get_mut(usize::from(self.len)).ok_or(entry)?;
        *slot = entry;
        self.len += 1;
        Ok(())
    }

    /// The dotted path of entry `index`'s `sub` field: `faults.noise.std_m` when the plan holds
    /// one entry of the kind (as before lists, and unambiguous), else `faults.noise[1].std_m`.
    pub fn field(&self, index: usize, sub: &str) -> String {
        let sep = if sub.is_empty() { "" } else { "." };
        if self.len() <= 1 {
            format!("{}{sep}{sub}", T::FIELD)
        } else {
            format!("{}[{index}]{sep}{sub}", T::FIELD)
        }
    }
}

impl<T: PlanEntry> Default for FaultEntries<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T> Deref for FaultEntries<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.items[..usize::from(self.len)]
    }
}

impl<T: PlanEntry> From<Option<T>> for FaultEntries<T> {
    fn from(entry: Option<T>) -> Self {
        let mut list = Self::new();
        if let Some(e) = entry {
            // cannot fail: the list was empty
            let _ = list.push(e);
        }
        list
    }
}

impl<T: PartialEq> PartialEq for FaultEntries<T> {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl<T: fmt::Debug> fmt::Debug for FaultEntries<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl<T: Serialize> Serialize for FaultEntries<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        // as the `Option<T>` this replaced: none absent, one a table
        match &**self {
            [] => s.serialize_none(),
            [one] => one.serialize(s),
            many => many.serialize(s),
        }
    }
}

impl<'de, T: PlanEntry + Deserialize<'de>> Deserialize<'de> for FaultEntries<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(EntriesVisitor(PhantomData))
    }
}

struct EntriesVisitor<T>(PhantomData<T>);

impl<'de, T: PlanEntry + Deserialize<'de>> Visitor<'de> for EntriesVisitor<T> {
    type Value = FaultEntries<T>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "a table or an array of at most {MAX_ENTRIES} tables")
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Self::Value, A::Error> {
        let one = T::deserialize(de::value::MapAccessDeserializer::new(map))?;
        Ok(Some(one).into())
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let mut list = FaultEntries::new();
        while let Some(entry) = seq.next_element::<T>()? {
            if list.push(entry).is_err() {
                // count the rest so the error says how many there were
                let mut n = MAX_ENTRIES + 1;
                while seq.next_element::<IgnoredAny>()?.is_some() {
                    n += 1;
                }
                return Err(de::Error::custom(format!(
                    "`{}`: {n} entries, at most {MAX_ENTRIES}",
                    T::FIELD
                )));
            }
        }
        Ok(list)
    }

    fn visit_none<E: de::Error>(self) -> Result<Self::Value, E> {
        Ok(FaultEntries::new())
    }

    fn visit_unit<E: de::Error>(self) -> Result<Self::Value, E> {
        Ok(FaultEntries::new())
    }

    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_any(self)
    }
}
