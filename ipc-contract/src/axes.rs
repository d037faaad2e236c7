//! The axes of one valve (its main spools, each with its own pilot and LVDT): how many a cycle
//! may carry ([`MAX_AXES`]) and the fixed-capacity container of one value per axis ([`Axes`]),
//! shared by the payloads, the core, the relay and the log.

/// Most axes a cycle carries: the dual-spool valve's two main spools (issue 18). A run uses
/// 1..=`MAX_AXES` of them (1 by default).
pub const MAX_AXES: usize = 2;

/// One value per axis: a fixed-capacity array, `len` of it used (allocation-free, `Copy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Axes<T> {
    len: u8,
    values: [T; MAX_AXES],
}

impl<T: Copy + Default> Axes<T> {
    /// One axis.
    pub fn one(value: T) -> Self {
        let mut values = [T::default(); MAX_AXES];
        values[0] = value;
        Self { len: 1, values }
    }

    /// `values.len()` axes (1..=`MAX_AXES`), or None.
    pub fn from_slice(values: &[T]) -> Option<Self> {
        if values.is_empty() || values.len() > MAX_AXES {
            return None;
        }
        let mut v = [T::default(); MAX_AXES];
        v[..values.len()].copy_from_slice(values);
        Some(Self {
            len: values.len() as u8,
            values: v,
        })
    }

    /// The same number of axes, each mapped.
    pub fn map<U: Copy + Default>(&self, f: impl Fn(T) -> U) -> Axes<U> {
        let mut values = [U::default(); MAX_AXES];
        for (out, v) in values.iter_mut().zip(self.as_slice()) {
            *out = f(*v);
        }
        Axes {
            len: self.len,
            values,
        }
    }

    /// The whole fixed array (unused slots hold `T::default()`), as a payload carries it.
    pub fn to_array(&self) -> [T; MAX_AXES] {
        self.values
    }
}

impl<T> Axes<T> {
    pub fn as_slice(&self) -> &[T] {
        &self.values[..usize::from(self.len)]
    }

    pub fn len(&self) -> usize {
        usize::from(self.len)
    }

    /// Never: an `Axes` has at least one axis.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Axis 0 (every `Axes` has it).
    pub fn first(&self) -> &T {
        &self.values[0]
    }
}

/// A run's axis count checked against [`MAX_AXES`]; the error names `what`.
pub fn check_axis_count(what: &str, n: usize) -> Result<usize, String> {
    if (1..=MAX_AXES).contains(&n) {
        Ok(n)
    } else {
        Err(format!(
            "{what}: {n} axes, the bench carries 1..={MAX_AXES}"
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_hold_one_to_max_values() {
        let a = Axes::one(1.5);
        assert_eq!((a.len(), a.as_slice(), *a.first()), (1, &[1.5][..], 1.5));
        let b = Axes::from_slice(&[1.0, 2.0]).unwrap();
        assert_eq!(b.map(|v| v * 2.0).as_slice(), &[2.0, 4.0]);
        assert_eq!(Axes::<f64>::from_slice(&[]), None);
        assert_eq!(Axes::from_slice(&[0.0; MAX_AXES + 1]), None);
        assert!(!b.is_empty());
        assert_eq!(a.to_array()[1], 0.0);
    }

    #[test]
    fn an_axis_count_outside_the_range_is_refused_by_name() {
        assert_eq!(check_axis_count("--axes", 2), Ok(2));
        let e = check_axis_count("--axes", 0).unwrap_err();
        assert!(e.contains("--axes") && e.contains("0 axes"), "{e}");
        assert!(check_axis_count("--axes", MAX_AXES + 1).is_err());
    }
}
