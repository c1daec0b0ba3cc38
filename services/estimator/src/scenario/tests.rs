//! The tests of scenarios: the shipped files against the built-ins, and the one-line errors of
//! bad files.

use super::*;

const PAPER_TOML: &str = include_str!("../../../../scenarios/paper.toml");

#[test]
fn shipped_paper_file_is_fig3() {
    let s = Scenario::from_toml(PAPER_TOML, "scenarios/paper.toml", "paper").unwrap();
    assert_eq!(s, Scenario::paper_fig3());
}

#[test]
fn shipped_resilience_file_is_the_built_in() {
    let text = include_str!("../../../../scenarios/resilience.toml");
    let s = Scenario::from_toml(text, "scenarios/resilience.toml", "resilience").unwrap();
    assert_eq!(s, Scenario::resilience());
    let a = s.attack.as_ref().unwrap();
    assert_eq!((a.nodes.as_slice(), a.start), (&[2][..], 500));
    assert_eq!(s.schemes[1].resilience.exclude, 1);
    assert!(!s.schemes[0].resilience.is_on());
}

#[test]
fn bad_attacks_and_resilience_are_refused() {
    let scheme = "[[scheme]]\nname = \"full\"\nmu = 0.1\n";
    let cases = [
        (
            format!("{BASE}[attack]\nnodes = [9]\nmodel = \"falsify\"\n{scheme}"),
            "attack.nodes must be node ids in 1..=N",
        ),
        (
            format!("{BASE}[attack]\nnodes = [1]\nmodel = \"lie\"\n{scheme}"),
            "attack.model must be one of",
        ),
        (
            format!("{BASE}[attack]\nnodes = [1]\nmodel = \"falsify\"\nstrength = 2.0\n{scheme}"),
            "(0, 1]",
        ),
        (
            format!("{BASE}[attack]\nnodes = [1]\nmodel = \"falsify\"\nbogus = 1\n{scheme}"),
            "unknown field",
        ),
        (
            format!(
                "{BASE}[[scheme]]\nname = \"full\"\nmu = 0.1\nresilience = {{ exclude = 2 }}\n"
            ),
            "resilience of full: resilience exclude = 2 leaves node 1 no neighbour",
        ),
        (
            format!(
                "{BASE}[[scheme]]\nname = \"full\"\nmu = 0.1\nresilience = {{ exclude = 1, window = 0 }}\n"
            ),
            "window must be at least 1",
        ),
    ];
    for (text, want) in cases {
        let e = err(&text);
        assert!(e.contains(want), "{e:?} should contain {want:?}");
        assert!(!e.contains('\n'), "{e:?} is not one line");
    }
    // F is checked against the honest nodes only: on a ring every node has 2 neighbours
    let ok = format!(
        "{BASE}[attack]\nnodes = [2]\nmodel = \"offset\"\n[[scheme]]\nname = \"full\"\nmu = 0.1\nresilience = {{ exclude = 1 }}\n"
    );
    let s = Scenario::from_toml(&ok, "x.toml", "x").unwrap();
    assert_eq!(s.schemes[0].resilience.window, 100);
}

#[test]
fn fig4_has_all_ranks() {
    let s = Scenario::paper_fig4();
    let labels = s.labels();
    assert_eq!(labels[0], "full");
    assert_eq!(labels[6], "reduced-dim-r6");
}

fn err(text: &str) -> String {
    Scenario::from_toml(text, "x.toml", "x")
        .unwrap_err()
        .to_string()
}

const BASE: &str = "[topology]\nkind = \"ring\"\nnodes = 4\n[combination]\nrule = \"metropolis\"\n";

#[test]
fn bad_files_give_one_line_errors() {
    let cases = [
        (format!("{BASE}bogus = 1\n[[scheme]]\nname = \"full\"\nmu = 0.1\n"), "unknown field"),
        (format!("{BASE}[[scheme]]\nname = \"full\"\nmu = -0.1\n"), "mu of full must be positive"),
        (format!("{BASE}[[scheme]]\nname = \"reduced-dim\"\nr = 7\nmu = 0.1\n"), "r = 7 must be in 1..=6"),
        (format!("{BASE}[[scheme]]\nname = \"warp\"\nmu = 0.1\n"), "unknown scheme `warp`"),
        (
            format!("{BASE}[[scheme]]\nname = \"full\"\nmu = 0.1\n[[scheme]]\nname = \"full\"\nmu = 0.2\n"),
            "both named `full`",
        ),
        (
            "[topology]\nkind = \"edges\"\nnodes = 4\nedges = [[1, 2], [3, 4]]\n[combination]\nrule = \"uniform\"\n[[scheme]]\nname = \"full\"\nmu = 0.1\n".to_string(),
            "disconnected",
        ),
        (
            "[topology]\nkind = \"edges\"\nnodes = 2\nedges = [[1, 2]]\n[combination]\nrule = \"matrix\"\nrows = [[0.5, 0.6], [0.5, 0.5]]\n[[scheme]]\nname = \"full\"\nmu = 0.1\n".to_string(),
            "row 1 sums to 1.1",
        ),
        (format!("{BASE}[[scheme]]\nname = \"full\"\nmu = [0.1, 0.2]\n"), "mu of full has 2 entries, expected 4"),
        ("not toml at all".to_string(), "x.toml, line 1"),
    ];
    for (text, want) in cases {
        let e = err(&text);
        assert!(e.contains(want), "{e:?} should contain {want:?}");
        assert!(!e.contains('\n'), "{e:?} is not one line");
    }
}

#[test]
fn unknown_names_are_rejected() {
    assert!(matches!(
        Scenario::load("no-such-thing"),
        Err(ConfigError::UnknownScenario(_))
    ));
    assert!(matches!(
        Scenario::load("/nonexistent/x.toml"),
        Err(ConfigError::Io { .. })
    ));
}
