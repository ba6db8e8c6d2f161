//! The replay page (`kinevo replay --html`) drawn by a real browser: headless Chromium (Debian's
//! `chromium`, installed by `.ci/run`) with the network shut off renders the page, and its
//! screenshots show the table and the ball where the simulation put them, the slider moving the
//! ball, and the table gone while the task has it off.

#![allow(clippy::unwrap_used)] // a test or an example: a panic is its failure report

mod support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use support::kinevo;

/// A grasp trial of the default 320 steps; the table goes away for its last steps, so a ball the
/// hand does not hold falls to the floor.
const EXPERIMENT: &str = "name = \"viewer\"\nseed = 3\n[task]\nkind = \"grasp\"\n\
                          [evolution]\nmode = \"pure\"\nparents = 2\ngenerations = 1\n\
                          [evolution.trials]\ninitial = 2\nthresholds = []\n\
                          [fitness]\nformula = \"0.1*dist + 0.2*touch + 0.5*grasp + 0.2*grasp_succ\"\n";
const WIDTH: u32 = 1000;
const HEIGHT: u32 = 700;

fn succeeded(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout
}

/// The browser, or None (and the test says it was skipped) where there is none; under
/// `KINEVO_CI=1` a missing browser fails.
fn chromium() -> Option<&'static str> {
    let found = Command::new("chromium")
        .arg("--version")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !found {
        let required = std::env::var("KINEVO_CI").is_ok_and(|v| v == "1");
        assert!(
            !required,
            "chromium is not installed (apt-get install chromium)"
        );
        eprintln!("skipped: chromium is not installed (apt-get install chromium)");
        return None;
    }
    Some("chromium")
}

/// A screenshot of `page` at `fragment` (e.g. `trial=0&step=5`), with every network request
/// failing: the page must need none.
fn screenshot(browser: &str, page: &Path, fragment: &str, dir: &Path) -> Image {
    let png = dir.join(format!("{}.png", fragment.replace(['=', '&'], "-")));
    let profile = dir.join("chromium-profile");
    let out = Command::new(browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu-sandbox",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--hide-scrollbars",
            "--proxy-server=127.0.0.1:9",
            "--host-resolver-rules=MAP * ~NOTFOUND",
            "--virtual-time-budget=5000",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--window-size={WIDTH},{HEIGHT}"))
        .arg(format!("--screenshot={}", png.display()))
        .arg(format!("file://{}#{fragment}", page.display()))
        .stdin(Stdio::null())
        .output()
        .unwrap();
    assert!(
        png.exists(),
        "chromium wrote no screenshot: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Image::read(&png)
}

struct Image {
    width: u32,
    height: u32,
    rgb: Vec<[u8; 3]>,
}

impl Image {
    fn read(path: &Path) -> Image {
        let mut decoder = png::Decoder::new(std::fs::File::open(path).unwrap());
        decoder.set_transformations(png::Transformations::normalize_to_color8());
        let mut reader = decoder.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size()];
        let info = reader.next_frame(&mut buf).unwrap();
        let channels = info.color_type.samples();
        let rgb = buf[..info.buffer_size()]
            .chunks(channels)
            .map(|p| [p[0], p[1], p[2]])
            .collect();
        Image {
            width: info.width,
            height: info.height,
            rgb,
        }
    }

    fn at(&self, x: f64, y: f64) -> [u8; 3] {
        let (x, y) = (x.round() as u32, y.round() as u32);
        self.rgb[(y.min(self.height - 1) * self.width + x.min(self.width - 1)) as usize]
    }

    /// Centre and count of the pixels `is` picks.
    fn centroid(&self, is: impl Fn([u8; 3]) -> bool) -> Option<([f64; 2], usize)> {
        let (mut sx, mut sy, mut n) = (0.0, 0.0, 0usize);
        for (i, p) in self.rgb.iter().enumerate() {
            if is(*p) {
                sx += (i as u32 % self.width) as f64;
                sy += (i as u32 / self.width) as f64;
                n += 1;
            }
        }
        (n > 0).then(|| ([sx / n as f64, sy / n as f64], n))
    }
}

/// The ball's orange, whatever the light on it.
fn is_ball([r, g, b]: [u8; 3]) -> bool {
    r > 140 && i32::from(r) - i32::from(b) > 90 && i32::from(r) - i32::from(g) > 40
}

/// The table's steel blue, whatever the light on it.
fn is_table([r, g, b]: [u8; 3]) -> bool {
    i32::from(b) - i32::from(r) > 30 && i32::from(g) - i32::from(r) > 10
}

/// The page's camera, projecting root-frame points to screenshot pixels as three.js does (a
/// perspective camera at `eye` looking at `target`, z up).
struct Camera {
    eye: [f64; 3],
    forward: [f64; 3],
    right: [f64; 3],
    up: [f64; 3],
    focal: f64,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt();
    a.map(|v| v / n)
}

impl Camera {
    fn of(page: &str) -> Camera {
        let data = page_data(page);
        let v = |k: &str| -> [f64; 3] {
            let a = data["camera"][k].as_array().unwrap();
            [0, 1, 2].map(|i| a[i].as_f64().unwrap())
        };
        let (eye, target) = (v("eye"), v("target"));
        let fov = data["camera"]["fov"].as_f64().unwrap().to_radians();
        let forward = unit(sub(target, eye));
        let right = unit(cross(forward, [0.0, 0.0, 1.0]));
        let up = cross(right, forward);
        Camera {
            eye,
            forward,
            right,
            up,
            focal: f64::from(HEIGHT) / 2.0 / (fov / 2.0).tan(),
        }
    }

    fn pixel(&self, p: [f64; 3]) -> [f64; 2] {
        let d = sub(p, self.eye);
        let depth = dot(d, self.forward);
        [
            f64::from(WIDTH) / 2.0 + self.focal * dot(d, self.right) / depth,
            f64::from(HEIGHT) / 2.0 - self.focal * dot(d, self.up) / depth,
        ]
    }
}

fn ball_at(csv: &str, step: usize) -> [f64; 3] {
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let row: Vec<f64> = csv
        .lines()
        .nth(1 + step)
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    ["ball_x", "ball_y", "ball_z"].map(|name| row[header.iter().position(|h| *h == name).unwrap()])
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

#[test]
fn a_replay_page_draws_the_table_and_the_ball_where_they_are_and_its_slider_moves_the_ball() {
    let dir = tempfile::tempdir().unwrap();
    let experiment = dir.path().join("viewer.toml");
    std::fs::write(&experiment, EXPERIMENT).unwrap();
    let run_dir = dir.path().join("run");
    succeeded(
        &kinevo()
            .args(["run", "--workers", "2", "--experiment"])
            .arg(&experiment)
            .arg("--run-dir")
            .arg(&run_dir)
            .output()
            .unwrap(),
    );
    let replay = succeeded(
        &kinevo()
            .args([
                "replay",
                "-g",
                "0",
                "-i",
                "0",
                "-t",
                "0",
                "--html",
                "--run-dir",
            ])
            .arg(&run_dir)
            .output()
            .unwrap(),
    );
    let page_path: PathBuf = replay
        .lines()
        .find_map(|l| l.strip_prefix("replay page: "))
        .unwrap_or_else(|| panic!("no page named: {replay}"))
        .into();
    assert_eq!(page_path, run_dir.join("replay/g0-c0-t0.html"));
    let page = std::fs::read_to_string(&page_path).unwrap();
    assert!(
        page.len() < 2 << 20,
        "a 320-step trial's page is {} bytes, over 2 MiB",
        page.len()
    );
    let csv = std::fs::read_to_string(run_dir.join("replay/g0-c0-t0.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 320);
    let (first, last) = (ball_at(&csv, 0), ball_at(&csv, 319));
    assert!(
        first[2] - last[2] > 0.1,
        "the ball falls when the table goes: {first:?} → {last:?}"
    );

    // Without -t, one page holds every trial of the candidate, behind a selector.
    succeeded(
        &kinevo()
            .args(["replay", "-g", "0", "-i", "0", "--html", "--run-dir"])
            .arg(&run_dir)
            .output()
            .unwrap(),
    );
    let all = std::fs::read_to_string(run_dir.join("replay/g0-c0.html")).unwrap();
    assert_eq!(
        all.matches("\"label\":\"trial ").count(),
        2,
        "both trials in one page"
    );

    let Some(browser) = chromium() else { return };
    let camera = Camera::of(&page);
    let before = screenshot(browser, &page_path, "trial=0&step=0", dir.path());
    let after = screenshot(browser, &page_path, "trial=0&step=319", dir.path());

    // The ball is drawn where the simulation had it, at both steps of the slider.
    for (image, ball, step) in [(&before, first, 0), (&after, last, 319)] {
        let (centre, pixels) = image
            .centroid(is_ball)
            .unwrap_or_else(|| panic!("step {step}: no ball-coloured pixel"));
        let expected = camera.pixel(ball);
        assert!(
            pixels > 200 && distance(centre, expected) < 15.0,
            "step {step}: the ball's {pixels} pixels centre at {centre:?}, projected {expected:?}"
        );
    }
    let (moved_from, _) = before.centroid(is_ball).unwrap();
    let (moved_to, _) = after.centroid(is_ball).unwrap();
    assert!(
        distance(moved_from, moved_to) > 30.0,
        "the slider moves the ball: {moved_from:?} → {moved_to:?}"
    );

    // The table (the default scene's: x −0.676..−0.276, y ±0.35, top at z −0.0826): on at step 0
    // (its colour at points of its top away from the ball, the arm and the information panel at
    // the top right), off at the last step (the grasp test), where the same points show no table.
    let table_points: Vec<[f64; 3]> = [(-0.62, 0.28), (-0.33, -0.28), (-0.62, 0.0)]
        .iter()
        .map(|&(x, y)| [x, y, -0.0826])
        .collect();
    for p in &table_points {
        let pixel = camera.pixel(*p);
        let (on, off) = (before.at(pixel[0], pixel[1]), after.at(pixel[0], pixel[1]));
        assert!(
            is_table(on),
            "table point {p:?} at {pixel:?} is {on:?} with the table on"
        );
        assert!(
            !is_table(off),
            "table point {p:?} at {pixel:?} is {off:?} with the table off"
        );
    }
}

/// A few demonstrations and a short fit: enough for a page of what the teacher did.
const TAUGHT: &str = "name = \"viewer-taught\"\nseed = 1\n[task]\nkind = \"grasp\"\n\
                      [evolution]\nmode = \"combined\"\nparents = 2\ngenerations = 1\n\
                      [teaching]\ndemonstrations = 2\nmax_iterations = 2\n\
                      [fitness]\nformula = \"0.5*grasp + 0.5*grasp_succ\"\n";

fn page_data(page: &str) -> serde_json::Value {
    let start = page
        .find("<script type=\"application/json\" id=\"replay\">")
        .unwrap();
    let json = &page[start..];
    let json = &json[json.find('>').unwrap() + 1..json.find("</script>").unwrap()];
    serde_json::from_str(json).unwrap()
}

#[test]
fn teach_writes_a_page_of_its_demonstrations_with_the_teachers_phases() {
    let dir = tempfile::tempdir().unwrap();
    let experiment = dir.path().join("taught.toml");
    std::fs::write(&experiment, TAUGHT).unwrap();
    let pages = dir.path().join("pages");
    let out = succeeded(
        &kinevo()
            .args(["teach", "--evaluate", "0", "--experiment"])
            .arg(&experiment)
            .arg("--out")
            .arg(dir.path().join("taught.json"))
            .arg("--replay-html")
            .arg(&pages)
            .output()
            .unwrap(),
    );
    let path = pages.join("viewer-taught-demonstrations.html");
    assert!(
        out.contains(&format!("demonstrations: {}", path.display())),
        "{out}"
    );
    let data = page_data(&std::fs::read_to_string(&path).unwrap());
    let trials = data["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2, "the two demonstrations teaching ran");
    for (k, trial) in trials.iter().enumerate() {
        assert_eq!(
            trial["label"],
            format!("demonstration {k} (did the task)"),
            "both held the ball"
        );
        // The teacher's phases, in order, one per step.
        let phases: Vec<&str> = trial["phase"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p.as_str().unwrap())
            .collect();
        assert_eq!(phases.len() as u64, trial["steps"].as_u64().unwrap());
        let mut order = phases.clone();
        order.dedup();
        assert_eq!(order, ["approach", "close", "lift"]);
        // Lifted: the ball ends above the table, held while the table is off.
        let height = trial["series"]
            .as_array()
            .unwrap()
            .iter()
            .find(|s| s["name"] == "ball height over table (m)")
            .unwrap()["values"]
            .as_array()
            .unwrap();
        let last = height.last().unwrap().as_f64().unwrap();
        assert!(last > 0.06, "demonstration {k}: the ball ends {last} m up");
        assert!(trial["table_on"].as_str().unwrap().ends_with("000"));
    }
}
