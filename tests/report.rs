//! `report.html` (SPEC §12): a whole run (packing, compaction, ejection, swelling, pore
//! analysis) writes one self-contained page that loads in headless Chromium without errors
//! and shows every figure. Where Chromium is absent the browser part skips with a message,
//! unless `TABLETDEM_REQUIRE_BROWSER=1` (set by `.ci/run`, which installs it).

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_tabletdem");

/// The Chromium binary on the PATH, or the skip rule.
fn chromium() -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let found = ["chromium", "chromium-browser", "google-chrome"]
        .iter()
        .flat_map(|name| std::env::split_paths(&path).map(move |d| d.join(name)))
        .find(|p| p.is_file());
    if found.is_none() {
        if std::env::var("TABLETDEM_REQUIRE_BROWSER").is_ok_and(|v| v == "1") {
            panic!("no Chromium found and TABLETDEM_REQUIRE_BROWSER=1");
        }
        eprintln!("SKIPPED: no Chromium found (apt-get install chromium) — browser check not run");
    }
    found
}

/// Loads `page` in headless Chromium; returns (DOM after load, stderr).
fn load(browser: &Path, page: &Path, profile: &Path) -> (String, String) {
    let o = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=10000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--dump-dom")
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("running chromium");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// The value of `attribute` on the `<body>` tag of `dom`.
fn body_attribute(dom: &str, attribute: &str) -> Option<String> {
    let body = &dom[dom.find("<body")?..];
    let tag = &body[..body.find('>')?];
    let at = tag.find(&format!("{attribute}=\""))? + attribute.len() + 2;
    Some(tag[at..at + tag[at..].find('"')?].to_string())
}

#[test]
fn a_run_writes_a_report_that_loads_and_shows_every_figure() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("r.toml");
    std::fs::write(
        &cfg,
        common::fast_tablet_toml(
            r#"{ material = "PH101", count = 200 }"#,
            0.3e-3,
            "time_scaling = 1e3",
            "[swelling]\nfront = { preset = \"ph101_eps22\" }\noutput_interval_s = 0.5\n\
             end_time_s = 3\n[analysis]\nmap_voxel_um = 4",
        ),
    )
    .unwrap();
    let out = dir.path().join("run");
    let o = Command::new(BIN)
        .arg("run")
        .arg(&cfg)
        .args(["--quiet", "--backend", "cpu", "--output"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let page = out.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: nothing is loaded from outside the page (the SVG namespace URI is a
    // name, not a fetch).
    for outside in [
        "src=\"http",
        "href=\"http",
        "<link",
        "@import",
        "src=\"file",
    ] {
        assert!(
            !html.contains(outside),
            "the page refers outside: {outside}"
        );
    }
    assert_eq!(
        html.matches("url(").count(),
        html.matches("url(#fig").count(),
        "only references to the page's own (figure-prefixed) ids"
    );
    let ids: Vec<&str> = html
        .split("id=\"")
        .skip(1)
        .filter_map(|s| s.split('"').next())
        .collect();
    let unique: std::collections::BTreeSet<&&str> = ids.iter().collect();
    assert_eq!(unique.len(), ids.len(), "ids are unique in the page");
    // Every figure the run made: 3 compaction and 3 disintegration plots, 4 pore plots,
    // and maps along x, y and z at 0, 1 and 3 s.
    let maps = std::fs::read_dir(out.join("maps"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "png")
        })
        .count();
    assert_eq!(maps, 9, "maps at 0, 1, 3 s along x, y, z");
    let expected = 3 + 3 + 4 + maps;
    assert_eq!(html.matches("<figure ").count(), expected);
    assert_eq!(html.matches("<figcaption>").count(), expected);
    for section in ["Settings", "Compaction", "Disintegration", "Figures"] {
        assert!(html.contains(&format!("<h2>{section}</h2>")), "{section}");
    }
    let Some(browser) = chromium() else {
        return;
    };
    let (dom, stderr) = load(&browser, &page, &dir.path().join("profile"));
    assert_eq!(
        body_attribute(&dom, "data-figures"),
        Some(expected.to_string()),
        "the check script ran and counted every figure"
    );
    assert_eq!(
        body_attribute(&dom, "data-broken"),
        Some(String::new()),
        "figures that did not render"
    );
    for line in stderr.lines() {
        assert!(
            !line.contains("CONSOLE") && !line.contains("Uncaught"),
            "page error: {line}"
        );
    }
}
