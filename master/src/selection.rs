//! Elitist (μ+μ) selection: the best μ of parents and offspring survive.

use std::cmp::Ordering;

/// Indices of the `mu` candidates with the highest fitness, best first.
///
/// Ties go to the lower index; candidates are laid out parents first, so a parent keeps its place
/// against an offspring of equal fitness, and the result never depends on sort stability or on
/// the order reports arrived in. NaN never reaches here (the master refuses it), but it would
/// sort last.
pub fn select_survivors(fitness: &[f64], mu: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..fitness.len()).collect();
    order.sort_by(|&a, &b| compare(fitness[b], fitness[a]).then(a.cmp(&b)));
    order.truncate(mu);
    order
}

fn compare(a: f64, b: f64) -> Ordering {
    match (a.is_nan(), b.is_nan()) {
        (true, true) => Ordering::Equal,
        (true, false) => Ordering::Less,
        (false, true) => Ordering::Greater,
        _ => a.total_cmp(&b),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_best_mu_of_two_mu() {
        let fitness = [0.1, 0.9, 0.3, 0.8, 0.2, 0.7];
        assert_eq!(select_survivors(&fitness, 3), vec![1, 3, 5]);
    }

    #[test]
    fn ties_go_to_the_lower_index_whatever_the_layout() {
        let fitness = [0.5, 0.2, 0.5, 0.5];
        assert_eq!(select_survivors(&fitness, 2), vec![0, 2]);
        assert_eq!(select_survivors(&[0.0; 6], 3), vec![0, 1, 2]);
    }

    #[test]
    fn nan_sorts_last() {
        assert_eq!(select_survivors(&[f64::NAN, 0.0, -1.0], 2), vec![1, 2]);
    }
}
