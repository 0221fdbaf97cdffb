//! Which pose a finished scan returns follows the deployment's scorer under `recommend =
//! "auto"`: a deployment that switches `[scorer] method` to the segmentation baseline must not
//! keep the network's rule (a 1-D force maximum on q_S's flat top lands anywhere).

use sono_bo::Recommend;
use sono_planner::setup::{self, PriorChoice, ScanRequest, VarsChoice};
use sono_rt_config::{Config, RecommendRule, ScorerMethod};

fn shipped(file: &str) -> Config {
    Config::load(format!(
        "{}/../../config/{file}",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn request() -> ScanRequest {
    ScanRequest {
        prior: PriorChoice::Zero,
        vars: VarsChoice::Xyf,
        max_evals: 50,
        fixed_force_n: None,
        demos_path: None,
    }
}

#[test]
fn the_shipped_files_pick_the_return_rule_from_the_scorer() {
    for file in ["sono.toml", "sono-real-arm.toml"] {
        let mut config = shipped(file);
        assert_eq!(config.planner.recommend, RecommendRule::Auto, "{file}");
        let mut rule_for = |method| {
            config.scorer.method = method;
            setup::bo_config(&config.planner, config.scorer.method, &request())
                .unwrap()
                .recommend
        };
        assert_eq!(
            rule_for(ScorerMethod::Learned),
            Recommend::PlateauForcePeak,
            "{file}"
        );
        assert_eq!(
            rule_for(ScorerMethod::Segmentation),
            Recommend::PlateauCentre,
            "{file}"
        );
    }
}

#[test]
fn an_explicit_rule_is_kept_whatever_the_scorer() {
    let rules = [
        (RecommendRule::BestObserved, Recommend::BestObserved),
        (RecommendRule::PosteriorMax, Recommend::PosteriorMax),
        (
            RecommendRule::ObservedPosteriorMax,
            Recommend::ObservedPosteriorMax,
        ),
        (RecommendRule::PlateauCentre, Recommend::PlateauCentre),
        (RecommendRule::PlateauForcePeak, Recommend::PlateauForcePeak),
    ];
    for (rule, want) in rules {
        for scorer in [ScorerMethod::Learned, ScorerMethod::Segmentation] {
            assert_eq!(setup::recommend(rule, scorer), want, "{rule:?} {scorer:?}");
        }
    }
}

#[test]
fn auto_is_read_from_the_file_and_a_misspelt_rule_is_refused() {
    let text = std::fs::read_to_string(format!(
        "{}/../../config/sono.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let bad = text.replacen("recommend = \"auto\"", "recommend = \"automatic\"", 1);
    assert_ne!(bad, text, "the shipped file sets recommend = \"auto\"");
    let err = Config::from_toml("sono.toml", &bad)
        .unwrap_err()
        .to_string();
    assert!(err.contains("recommend"), "{err}");
    assert!(err.contains("automatic"), "{err}");
}
