//! The report's sentences on where our numbers and the paper's differ. Every comparison a
//! sentence states — low or high, shrinks or grows, holds or fails, how many times — is decided
//! here from the run's own numbers and the paper's published ones (Table 1, and the bounds its
//! text gives for Fig 4), never written in advance: change a number and the sentence changes
//! with it (tests below).

use super::{FigureSummary, Table1Row, Table1Station, paper_source};
use crate::physics::Vec3;

/// What the paper's text says of Fig 4a's location error: "< 0.2 m", m.
const FIG4A_PAPER_BOUND_M: f64 = 0.2;
/// What it says of Fig 4b's: "up to 2 m", m.
const FIG4B_PAPER_BOUND_M: f64 = 2.0;

/// Smallest and largest of `f` over `rows`.
fn range(rows: &[Table1Row], f: impl Fn(&Table1Row) -> f64) -> (f64, f64) {
    rows.iter()
        .map(f)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
            (lo.min(x), hi.max(x))
        })
}

/// The side of zero a range of signed errors (truth − estimate) lies on, in words.
fn side((lo, hi): (f64, f64)) -> &'static str {
    if lo > 0.0 {
        "low"
    } else if hi < 0.0 {
        "high"
    } else {
        "both low and high"
    }
}

/// `ours` against `theirs` in words: "about the same as" within 25 %, otherwise how many times
/// smaller or larger.
fn compared(ours: f64, theirs: f64) -> String {
    let r = ours / theirs;
    if (0.8..=1.25).contains(&r) {
        "about the same as".into()
    } else if r < 1.0 {
        format!("{:.1}× smaller than", 1.0 / r)
    } else {
        format!("{r:.1}× larger than")
    }
}

/// Plain statements of where our numbers and the paper's differ, computed from the report.
pub fn notes(table1: &[Table1Station], figures: &[FigureSummary]) -> Vec<String> {
    let fig = |key: &str| figures.iter().find(|f| f.key == key).unwrap_or(&figures[0]);
    let (near, far) = (&table1[0], &table1[1]);
    let mut n = vec![];

    // Table 1 near, noise-free: the linearised model's bias against the paper's error.
    let bias = range(&near.noise_free, |r| r.preset_m - r.linearized_m);
    let paper = range(&near.noise_free, |r| r.preset_m - r.paper_m);
    let (_, exact_err) = range(&near.noise_free, |r| (r.exact_m - r.preset_m).abs());
    let mean = |(lo, hi): (f64, f64)| 0.5 * (lo.abs() + hi.abs());
    let times = mean(paper) / mean(bias);
    let verdict = if times > 1.5 {
        "the rest of the paper's error is not the model's bias (its noise draw or its solver)"
    } else {
        "the model's bias accounts for the paper's error"
    };
    n.push(format!(
        "Table 1, (20, 20, 100) m: noise-free, the paper's own model (Eq 7) is biased {} by {:.1e} to {:.1e} m — Eq 7 is first order in h/|r|. The paper's estimates are {} by {:.0e} to {:.0e} m, {times:.1}× that bias: {verdict}. The exact model recovers every Δh to {:.0e} m.",
        side(bias),
        bias.0.abs().min(bias.1.abs()),
        bias.0.abs().max(bias.1.abs()),
        side(paper),
        paper.0.abs().min(paper.1.abs()),
        paper.0.abs().max(paper.1.abs()),
        exact_err.max(1e-15),
    ));

    // Table 1 near, σ = 1 pT: ours against the paper's published errors.
    let (_, noisy_exact) = range(&near.sigma_1pt, |r| (r.exact_m - r.preset_m).abs());
    let (_, noisy_blind) = range(&near.sigma_1pt, |r| (r.blind_m - r.preset_m).abs());
    let (paper_lo, paper_hi) = range(&near.sigma_1pt, |r| (r.paper_m - r.preset_m).abs());
    n.push(format!(
        "Table 1 with σ = 1 pT at (20, 20, 100) m: our exact fit errs by at most {noisy_exact:.1e} m and the blind one (source unknown) by at most {noisy_blind:.1e} m; the paper's estimates err by {paper_lo:.1e} to {paper_hi:.1e} m: our worst is {} the paper's best.",
        compared(noisy_exact.max(noisy_blind), paper_lo)
    ));

    // Table 1 far: the bias, the gradient and the noise there.
    let (_, near_bias) = range(&near.noise_free, |r| (r.preset_m - r.linearized_m).abs());
    let (_, far_bias) = range(&far.noise_free, |r| (r.preset_m - r.linearized_m).abs());
    let (_, near_blind) = range(&near.sigma_1pt, |r| (r.blind_m - r.preset_m).abs());
    let (_, far_blind) = range(&far.sigma_1pt, |r| (r.blind_m - r.preset_m).abs());
    let src = paper_source();
    let ratio = src.gradient(&Vec3::from(near.station_m)).norm()
        / src.gradient(&Vec3::from(far.station_m)).norm();
    let bias_goes = if far_bias < near_bias {
        "shrinks"
    } else {
        "grows"
    };
    let place = if far_blind > near_blind {
        "worse"
    } else {
        "better"
    };
    n.push(format!(
        "Table 1, (−300, 20, 100) m: the linearised bias {bias_goes} from {near_bias:.1e} m near the target to {far_bias:.1e} m; the gradient there is {ratio:.0}× weaker, and with σ = 1 pT the blind fit errs by up to {far_blind:.1e} m against {near_blind:.1e} m near: the far station is the {place} place to calibrate."
    ));

    // Fig 4a: the paper's "< 0.2 m", noise-free and with σ = 1 pT.
    let f4a = fig("fig4a");
    let (clean, noisy) = (
        f4a.noise_free.max_location_error_m,
        f4a.sigma_1pt.max_location_error_m,
    );
    let holds = match (clean < FIG4A_PAPER_BOUND_M, noisy < FIG4A_PAPER_BOUND_M) {
        (true, true) => "holds noise-free and with σ = 1 pT",
        (true, false) => "holds noise-free but not with σ = 1 pT",
        (false, true) => "fails noise-free, and holds with σ = 1 pT",
        (false, false) => "fails noise-free and with σ = 1 pT",
    };
    n.push(format!(
        "Fig 4a: noise-free Euler errs by at most {clean:.3} m (finite differences); with σ = 1 pT by up to {noisy:.2} m: the paper's \"< 0.2 m\" {holds}."
    ));

    // Fig 4b: the paper's "up to 2 m".
    let f4b = fig("fig4b");
    let uncorrected = f4b.noise_free.max_location_error_m;
    n.push(format!(
        "Fig 4b: Δh = 0.005 m costs {uncorrected:.2} m at the line's ends noise-free ({:.2} m with noise), {} the paper's \"up to 2 m\".",
        f4b.sigma_1pt.max_location_error_m,
        compared(uncorrected, FIG4B_PAPER_BOUND_M)
    ));

    // Fig 6: Eq 17 as printed against no correction at all; with the sign fixed.
    let printed = fig("fig6_paper_sign").noise_free.max_location_error_m;
    let effect = if printed > uncorrected {
        format!(
            "makes the error {:.1}× what it is uncorrected",
            printed / uncorrected
        )
    } else {
        format!(
            "leaves {:.0} % of the uncorrected error",
            100.0 * printed / uncorrected
        )
    };
    n.push(format!(
        "Fig 6: Eq 17's sign is wrong in the paper (G − G′ ≈ −G Δh/2h): applied as printed it {effect} ({printed:.2} m against {uncorrected:.2} m, noise-free). With the sign fixed, correcting with our exact Δh brings the maximum to {:.3} m (median {:.1e} m) noise-free; the nonlinear fit with the offsets reaches {:.1e} m, and the joint fit {:.1e} m with σ = 1 pT.",
        fig("fig6_exact").noise_free.max_location_error_m,
        fig("fig6_exact").noise_free.median_location_error_m,
        fig("nonlinear").noise_free.max_location_error_m,
        fig("joint").sigma_1pt.max_location_error_m
    ));
    n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::jobs::simulate::Summary;

    fn summary(max: f64) -> Summary {
        Summary {
            max_location_error_m: max,
            median_location_error_m: max / 2.0,
            max_moment_error_am2: 0.0,
            median_moment_error_am2: 0.0,
        }
    }

    fn figure(key: &'static str, clean: f64, noisy: f64) -> FigureSummary {
        FigureSummary {
            key,
            figure: "",
            what: String::new(),
            paper: "",
            noise_free: summary(clean),
            sigma_1pt: summary(noisy),
        }
    }

    fn row(preset: f64, paper: f64, linearized: f64, exact: f64, blind: f64) -> Table1Row {
        Table1Row {
            preset_m: preset,
            paper_m: paper,
            linearized_m: linearized,
            exact_m: exact,
            blind_m: blind,
        }
    }

    /// A report's numbers as the paper's run gives them roughly, and `notes` of them.
    fn inputs() -> (Vec<Table1Station>, Vec<FigureSummary>) {
        let near = Table1Station {
            station_m: [20.0, 20.0, 100.0],
            noise_free: vec![row(0.005, 0.0045, 0.00495, 0.005, 0.005)],
            sigma_1pt: vec![row(0.005, 0.0045, 0.00495, 0.005_001, 0.005_002)],
        };
        let far = Table1Station {
            station_m: [-300.0, 20.0, 100.0],
            noise_free: vec![row(0.005, 0.0049, 0.004_999, 0.005, 0.005)],
            sigma_1pt: vec![row(0.005, 0.0049, 0.004_999, 0.0051, 0.0052)],
        };
        let figures = vec![
            figure("fig4a", 0.01, 0.76),
            figure("fig4b", 1.5, 1.6),
            figure("fig6_paper_sign", 2.85, 2.9),
            figure("fig6_exact", 0.21, 0.3),
            figure("nonlinear", 1e-7, 1e-3),
            figure("joint", 1e-6, 1e-4),
        ];
        (vec![near, far], figures)
    }

    #[test]
    fn each_comparison_follows_the_numbers() {
        let (table1, mut figures) = inputs();
        let n = notes(&table1, &figures);
        assert!(n[0].contains("biased low"), "{}", n[0]);
        assert!(n[0].contains("10.0× that bias"), "{}", n[0]);
        assert!(n[0].contains("is not the model's bias"), "{}", n[0]);
        assert!(n[2].contains("shrinks"), "{}", n[2]);
        assert!(n[2].contains("the worse place"), "{}", n[2]);
        assert!(
            n[3].contains("holds noise-free but not with σ = 1 pT"),
            "{}",
            n[3]
        );
        assert!(
            n[4].contains("1.3× smaller than the paper's \"up to 2 m\""),
            "{}",
            n[4]
        );
        assert!(
            n[5].contains("makes the error 1.9× what it is uncorrected"),
            "{}",
            n[5]
        );

        // Weaker noise: Fig 4a's bound holds with it too.
        figures[0].sigma_1pt.max_location_error_m = 0.15;
        assert!(notes(&table1, &figures)[3].contains("holds noise-free and with σ = 1 pT"));
        // Eq 17 as printed halving the error instead.
        figures[2].noise_free.max_location_error_m = 0.75;
        assert!(notes(&table1, &figures)[5].contains("leaves 50 % of the uncorrected error"));
        // Fig 4b at the paper's own figure.
        figures[1].noise_free.max_location_error_m = 2.1;
        assert!(notes(&table1, &figures)[4].contains("about the same as"));
    }

    #[test]
    fn table_1_sentences_follow_the_numbers() {
        let (mut table1, figures) = inputs();
        // A model biased high, the paper's error no larger than that bias.
        table1[0].noise_free[0].linearized_m = 0.0055;
        table1[0].noise_free[0].paper_m = 0.0055;
        let n = notes(&table1, &figures);
        assert!(n[0].contains("biased high"), "{}", n[0]);
        assert!(n[0].contains("accounts for the paper's error"), "{}", n[0]);
        // The far station calibrating better than the near one.
        table1[1].sigma_1pt[0].blind_m = 0.005_000_1;
        table1[1].noise_free[0].linearized_m = 0.004;
        let n = notes(&table1, &figures);
        assert!(n[2].contains("the better place"), "{}", n[2]);
        assert!(n[2].contains("grows"), "{}", n[2]);
        // Ours against the paper's errors with noise.
        assert!(n[1].contains("smaller than the paper's best"), "{}", n[1]);
    }
}
