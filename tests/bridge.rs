//! The bridge end to end: the robot's pipeline and a far machine's bridge, each in its own
//! processes and shared memory, over Zenoh on loopback.

use std::time::Duration;

use e2e::fleet::{Fleet, Identity};
use e2e::{
    KilledOnDrop, Process, RunFiles, free_port, kill, predictions_of, read_report, repository,
    run_to_completion, scratch, send_signal, shipped_model, unique_prefix,
};

/// The far machine's and the robot's certificates, for a bridge over mutual TLS.
struct FleetTls {
    far: Identity,
    robot: Identity,
}

/// A `bridge` on the far machine: a Zenoh peer in its own process, listening on loopback
/// only (no multicast scouting, so it meets no other test's peers), on the far machine's own
/// iceoryx2 `prefix`, over mutual TLS with `tls`. Returns it once it printed `ready`, the
/// run's TOML file whose `[bridge]` connects to it (and forwards one tick's readings in
/// `samples_every`), and the endpoints another peer joins, comma-separated: the far one
/// and the robot's (a far side over TLS hands the robot's messages to no other peer).
fn far_bridge(
    dir: &std::path::Path,
    robot: &str,
    command: &[&str],
    prefix: &str,
    ready: &str,
    samples_every: Option<u64>,
    tls: Option<&FleetTls>,
) -> (Process, std::path::PathBuf, String) {
    let scheme = if tls.is_some() { "tls" } else { "tcp" };
    let endpoint = format!("{scheme}/127.0.0.1:{}", free_port());
    let mut args: Vec<String> = command.iter().map(|a| a.to_string()).collect();
    args.extend(["--robot", robot, "--listen", &endpoint].map(String::from));
    let mut robot_tls = String::new();
    let robot_endpoint = format!("{scheme}/127.0.0.1:{}", free_port());
    let robot_args = format!("\"--connect={endpoint}\", \"--listen={robot_endpoint}\"");
    let endpoints = format!("{endpoint},{robot_endpoint}");
    if let Some(tls) = tls {
        args.extend(tls.far.args());
        let path = |p: &std::path::Path| p.display().to_string();
        robot_tls = format!(
            "tls_ca = {:?}\ntls_cert = {:?}\ntls_key = {:?}\n",
            path(&tls.robot.ca),
            path(&tls.robot.cert),
            path(&tls.robot.key)
        );
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut far = Process::start("bridge", &args, prefix);
    far.wait_for_line(ready, Duration::from_secs(30));
    let config = dir.join("run.toml");
    let samples = samples_every
        .map(|n| format!("samples_every = {n}\n"))
        .unwrap_or_default();
    std::fs::write(
        &config,
        format!("[bridge]\nrobot = \"{robot}\"\nargs = [{robot_args}]\n{samples}{robot_tls}"),
    )
    .unwrap();
    (far, config, endpoints)
}

/// `bridge receive` as the far machine, with no shared memory, recording into `dir/far`; as
/// [`far_bridge`].
fn far_receiver(
    dir: &std::path::Path,
    robot: &str,
    silence_timeout: &str,
    samples_every: Option<u64>,
) -> (Process, std::path::PathBuf, String) {
    let far = dir.join("far");
    far_bridge(
        dir,
        robot,
        &[
            "receive",
            "--silence-timeout",
            silence_timeout,
            "--out",
            far.to_str().unwrap(),
        ],
        "unused",
        "bridge: recording",
        samples_every,
        None,
    )
}

/// A run's readings as its recorder recorded them in `run.mcap`: values by stream and
/// sequence.
fn recorded_readings(mcap: &std::path::Path) -> std::collections::BTreeMap<(u64, u64), serde_json::Value> {
    let bytes = std::fs::read(mcap).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| m.channel.topic.ends_with("/sample"))
        .map(|m| {
            let reading: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let key = (
                reading["stream"].as_u64().unwrap(),
                reading["sequence"].as_u64().unwrap(),
            );
            (key, reading["values"].clone())
        })
        .collect()
}

#[test]
fn a_zenoh_peer_in_another_process_receives_every_prediction_the_recorder_logged_and_the_monitored_readings()
{
    let dir = scratch("zenoh");
    let robot = format!("e2e{}", std::process::id());
    let (mut receiver, config, _) = far_receiver(&dir, &robot, "30", Some(50));
    let prefix = unique_prefix("zenoh");
    let _cleanup = RunFiles(prefix.clone());
    let local = dir.join("local");
    let tour = ["--max", "--walks-per-terrain", "1", "--walk-seconds", "2.5"];
    let args = [
        "--config",
        config.to_str().unwrap(),
        "--record-samples",
        "--out",
        local.to_str().unwrap(),
    ];
    let stderr = run_to_completion(&prefix, &[&tour[..], &args[..]].concat());
    assert!(stderr.contains("pipeline: started bridge (pid"), "{stderr}");
    let status = receiver.wait(Duration::from_secs(30));
    assert!(status.success(), "{}", receiver.stderr_text());

    // The far side's log, line for line, is the local recorder's: every window, its class and
    // its probabilities.
    let far = dir.join("far");
    let (here, there) = (predictions_of(&local), predictions_of(&far));
    assert!(here.len() > 50, "{} predictions", here.len());
    assert_eq!(there, here);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(far.join("receive.json")).unwrap()).unwrap();
    assert_eq!(summary["received"].as_u64(), Some(here.len() as u64), "{summary}");
    assert_eq!(
        (
            &summary["lost"],
            &summary["last_health"]["dropped"],
            &summary["ended"]
        ),
        (&0.into(), &0.into(), &true.into()),
        "{summary}"
    );
    assert_eq!(summary["hop"]["count"].as_u64(), Some(here.len() as u64));
    let report = read_report(&local);
    assert_eq!(
        (report["complete"].as_bool(), report["lost"].as_u64()),
        (Some(true), Some(0))
    );

    // The monitored readings: of one tick in 50, each with the values the local recorder put
    // in run.mcap. The monitor service is lossy, so the bridge may miss some in a --max
    // replay; the counts say how many, and close from the publisher to the far side.
    let recorded = recorded_readings(&local.join("run.mcap"));
    assert_eq!(recorded.len(), 32_000);
    let text = std::fs::read_to_string(far.join("samples.jsonl")).unwrap();
    let mut far_readings = 0;
    for line in text.lines() {
        let reading: serde_json::Value = serde_json::from_str(line).unwrap();
        let (stream, sequence) = (
            reading["stream"].as_u64().unwrap(),
            reading["sequence"].as_u64().unwrap(),
        );
        assert_eq!(sequence % 50, 0, "{line}");
        assert_eq!(reading["values"], recorded[&(stream, sequence)], "{line}");
        far_readings += 1;
    }
    assert!(far_readings > 0);
    let health = &summary["last_health"];
    let count = |value: &serde_json::Value| value.as_u64().unwrap();
    assert_eq!(count(&summary["samples_received"]), far_readings, "{summary}");
    assert_eq!(count(&summary["samples_lost"]), 0, "{summary}");
    assert_eq!(
        count(&health["samples_forwarded"]) + count(&health["samples_dropped"]),
        count(&health["samples_received"]),
        "{summary}"
    );
    // 8000 ticks, one in 50, four feet.
    assert_eq!(
        count(&health["samples_received"]) + count(&health["samples_overwritten"]),
        160 * 4,
        "{summary}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bridge_killed_mid_run_leaves_the_local_run_whole_and_the_far_side_its_predictions() {
    let dir = scratch("zenoh-killed");
    let robot = format!("e2ekilled{}", std::process::id());
    // Every reading to the bridge's monitor service: it overflows within milliseconds of the
    // bridge's stop below.
    let (mut receiver, config, _) = far_receiver(&dir, &robot, "2", Some(1));
    let prefix = unique_prefix("zenohkilled");
    let _cleanup = RunFiles(prefix.clone());
    let local = dir.join("local");
    // 20 s of stream at 4x: about 5 s, 100 contacts.
    let mut run = Process::start(
        "pipeline",
        &[
            "run",
            "--prefix",
            &prefix,
            "--config",
            config.to_str().unwrap(),
            "--speed",
            "4",
            "--walks-per-terrain",
            "1",
            "--walk-seconds",
            "2.5",
            "--out",
            local.to_str().unwrap(),
        ],
        &prefix,
    );
    let line = run.wait_for_line("pipeline: started bridge (pid ", Duration::from_secs(60));
    let pid: u32 = line
        .split("(pid ")
        .nth(1)
        .and_then(|rest| rest.trim_end_matches(')').parse().ok())
        .unwrap();
    run.wait_for_line("pipeline: started publisher", Duration::from_secs(60));
    std::thread::sleep(Duration::from_secs(1));
    // Stalled longer than the publisher's 2 s bound on a reader that takes nothing: only a
    // lossy monitor service lets the replay go on meanwhile.
    send_signal(pid, rustix::process::Signal::STOP);
    std::thread::sleep(Duration::from_millis(2500));
    kill(pid);
    let status = run.wait(Duration::from_secs(60));
    let stderr = run.stderr_text();
    assert!(status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "the bridge (pid {pid}) killed by signal 9 (SIGKILL) while streaming; the run goes on without it"
        )),
        "{stderr}"
    );
    let report = read_report(&local);
    assert_eq!(
        (report["complete"].as_bool(), report["lost"].as_u64()),
        (Some(true), Some(0))
    );

    // The far side gives up on the silent robot, naming it, and keeps what it got: the
    // predictions of the first seconds, each as the recorder logged it.
    let status = receiver.wait(Duration::from_secs(30));
    let far_stderr = receiver.stderr_text();
    assert!(!status.success(), "{far_stderr}");
    assert!(
        far_stderr.contains(&format!("nothing from {robot:?} for")),
        "{far_stderr}"
    );
    let (here, there) = (predictions_of(&local), predictions_of(&dir.join("far")));
    assert!(
        !there.is_empty() && there.len() < here.len(),
        "{} of {}",
        there.len(),
        here.len()
    );
    for p in &there {
        assert!(here.contains(p), "{p:?}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The robot's run of `tour` republished on a far machine with its own recorder and its own
/// shared memory (over mutual TLS with `tls`), while `beside` (given the far endpoint) runs:
/// the local and far output folders, and `bridge republish`'s stderr, once all have ended.
fn republished_to_a_far_recorder(
    dir: &std::path::Path,
    robot: &str,
    tour: &[&str],
    tls: Option<&FleetTls>,
    beside: impl FnOnce(&str) -> Option<std::process::Child>,
) -> (std::path::PathBuf, std::path::PathBuf, String) {
    let (prefix, far_prefix) = (unique_prefix("zenohrobot"), unique_prefix("zenohfar"));
    let (_cleanup, _far_cleanup) = (RunFiles(prefix.clone()), RunFiles(far_prefix.clone()));
    let shipped = shipped_model();
    let model = shipped.to_str().unwrap();
    // The far machine: its own recorder on its own shared memory, fed by `bridge republish`.
    let far = dir.join("far");
    let mut recorder = Process::start(
        "pipeline",
        &["recorder", "--model", model, "--out", far.to_str().unwrap()],
        &far_prefix,
    );
    recorder.wait_for_line("waiting for a classifier", Duration::from_secs(30));
    let (mut republisher, config, endpoint) = far_bridge(
        dir,
        robot,
        &["republish", "--model", model, "--silence-timeout", "30"],
        &far_prefix,
        "-> \"terrain/predictions\" of this machine",
        None,
        tls,
    );
    let local = dir.join("local");
    let args = [
        "--config",
        config.to_str().unwrap(),
        "--out",
        local.to_str().unwrap(),
    ];
    let mut run = Process::start(
        "pipeline",
        &[&["run", "--prefix", prefix.as_str()][..], tour, &args[..]].concat(),
        &prefix,
    );
    let beside = beside(&endpoint);
    let status = run.wait(Duration::from_secs(300));
    assert!(status.success(), "{}", run.stderr_text());
    if let Some(mut beside) = beside {
        let status = beside.wait().unwrap();
        assert!(status.success(), "beside the run: {status}");
    }
    let status = republisher.wait(Duration::from_secs(30));
    let stderr = republisher.stderr_text();
    assert!(status.success(), "{stderr}");
    // The far recorder ends by itself: the robot's ends of stream came through too.
    let status = recorder.wait(Duration::from_secs(30));
    assert!(status.success(), "{}", recorder.stderr_text());
    (local, far, stderr)
}

/// 20 s of stream at 4x: a rogue beside it has the time to watch and to put.
const ROGUE_TOUR: [&str; 6] = [
    "--walks-per-terrain",
    "1",
    "--walk-seconds",
    "2.5",
    "--speed",
    "4",
];

/// The far report is the robot's: complete, every window accounted for, the same scores.
fn assert_far_report_is_the_robots(local: &std::path::Path, far: &std::path::Path) {
    let (local_report, far_report) = (read_report(local), read_report(far));
    for field in [
        "complete",
        "lost",
        "predictions_received",
        "windows_published",
        "samples_sent",
        "accuracy",
        "acc_min",
        "confusion",
        "contacts",
        "model_digest",
        "engine",
    ] {
        assert_eq!(far_report[field], local_report[field], "{field}");
    }
    assert_eq!(
        (far_report["complete"].as_bool(), far_report["lost"].as_u64()),
        (Some(true), Some(0))
    );
}

#[test]
fn a_recorder_on_another_machine_takes_the_robots_predictions_back_through_its_own_shared_memory() {
    let dir = scratch("zenoh-back");
    let robot = format!("e2eback{}", std::process::id());
    let tour = ["--max", "--walks-per-terrain", "1", "--walk-seconds", "2.5"];
    let (local, far, stderr) = republished_to_a_far_recorder(&dir, &robot, &tour, None, |_| None);
    let (here, there) = (predictions_of(&local), predictions_of(&far));
    assert!(here.len() > 50, "{} predictions", here.len());
    assert_eq!(there, here);
    assert!(
        stderr.contains(&format!(
            "{n} predictions received of {n} forwarded (0 dropped on the robot); {n} predictions and 4 ends of stream republished",
            n = here.len()
        )),
        "{stderr}"
    );
    assert_far_report_is_the_robots(&local, &far);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_rogue_peers_forged_replayed_malformed_and_oversized_messages_never_reach_the_far_report() {
    let python = e2e::clients_python();
    let dir = scratch("zenoh-rogue");
    let robot = format!("e2erogue{}", std::process::id());
    let rogue_out = dir.join("rogue.jsonl");
    let (local, far, stderr) = republished_to_a_far_recorder(&dir, &robot, &ROGUE_TOUR, None, |endpoint| {
        let script = repository().join("tests/python/rogue_peer.py");
        let stdout = std::fs::File::create(&rogue_out).unwrap();
        Some(
            std::process::Command::new(&python)
                .arg(script)
                .args([robot.as_str(), endpoint])
                .stdout(stdout)
                .spawn()
                .unwrap(),
        )
    });
    let (here, there) = (predictions_of(&local), predictions_of(&far));
    assert!(here.len() > 50, "{} predictions", here.len());
    assert_eq!(there, here);
    assert_far_report_is_the_robots(&local, &far);
    // Every message it put was refused for the reason it was forged for, and counted.
    let mut expected = std::collections::BTreeMap::<String, u64>::new();
    for line in std::fs::read_to_string(&rogue_out).unwrap().lines() {
        let put: serde_json::Value = serde_json::from_str(line).unwrap();
        *expected
            .entry(put["expect"].as_str().unwrap().to_owned())
            .or_default() += 1;
    }
    assert_eq!(expected.values().sum::<u64>(), 12, "{expected:?}");
    // In the order the bridge lists them (docs/bridge.md, what the far side admits).
    let order = [
        "oversized",
        "malformed",
        "out_of_range",
        "not_finite",
        "replayed",
        "other_model",
        "unknown_class",
    ];
    let reasons: Vec<String> = order
        .iter()
        .filter_map(|r| expected.get(*r).map(|n| format!("{n} {r}")))
        .collect();
    let refused = format!("; 12 refused ({}); ", reasons.join(", "));
    assert!(stderr.contains(&refused), "{refused} in {stderr}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_far_receiver_gives_up_on_a_silent_robot_while_a_rogue_floods_it() {
    let python = e2e::clients_python();
    let dir = scratch("zenoh-flood");
    let robot = format!("e2eflood{}", std::process::id());
    let far = dir.join("far");
    let (mut receiver, _, endpoint) = far_bridge(
        &dir,
        &robot,
        &[
            "receive",
            "--silence-timeout",
            "2",
            "--out",
            far.to_str().unwrap(),
        ],
        "unused",
        "bridge: recording",
        None,
        None,
    );
    // No robot at all; a rogue puts what is refused, every 50 ms for far longer than the
    // silence timeout.
    let mut rogue = KilledOnDrop(
        std::process::Command::new(&python)
            .arg(repository().join("tests/python/rogue_peer.py"))
            .args([robot.as_str(), endpoint.as_str(), "--flood", "60"])
            .spawn()
            .unwrap(),
    );
    let status = receiver.wait(Duration::from_secs(50));
    let stderr = receiver.stderr_text();
    // It gave up on the robot while the flood went on.
    let flooding = rogue.0.try_wait().unwrap().is_none();
    drop(rogue);
    assert!(flooding, "the flood ended before the receiver did: {stderr}");
    assert!(!status.success(), "{stderr}");
    assert!(stderr.contains(&format!("nothing from {robot:?}")), "{stderr}");
    assert!(stderr.contains("(malformed)"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(far.join("receive.json")).unwrap()).unwrap();
    assert_eq!(summary["received"], 0, "{summary}");
    assert!(summary["refused"]["malformed"].as_u64().unwrap() > 0, "{summary}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn over_mutual_tls_only_the_robots_certificate_puts_and_a_peer_without_the_fleets_cannot_join() {
    let python = e2e::clients_python();
    let dir = scratch("zenoh-tls");
    let robot = format!("e2etls{}", std::process::id());
    let certs = dir.join("certs");
    let fleet = Fleet::new(&certs, "fleet");
    let tls = FleetTls {
        far: fleet.identity("far-1", &fleet),
        robot: fleet.identity(&robot, &fleet),
    };
    // A machine of the fleet that is not the robot, and one outside the fleet that names
    // itself the robot.
    let rogue = fleet.identity("rogue-1", &fleet);
    let stranger = Fleet::new(&certs, "outside").identity(&robot, &fleet);
    let script = repository().join("tests/python/rogue_peer.py");
    let peer = |endpoint: &str, identity: &[(&str, &std::path::Path)], extra: &[&str]| {
        let mut command = std::process::Command::new(&python);
        command.arg(&script).args([robot.as_str(), endpoint]).args(extra);
        for (option, path) in identity {
            command.arg(option).arg(path);
        }
        command
    };
    let rogue_out = dir.join("rogue.jsonl");
    let fleet_ca = fleet.ca();
    let mut refusals = Vec::new();
    let (local, far, stderr) =
        republished_to_a_far_recorder(&dir, &robot, &ROGUE_TOUR, Some(&tls), |endpoint| {
            // Without a certificate, and with one the fleet's CA did not sign: not let in.
            let no_certificate = [("--ca", fleet_ca.as_path())];
            let outside = [
                ("--ca", fleet_ca.as_path()),
                ("--cert", stranger.cert.as_path()),
                ("--key", stranger.key.as_path()),
            ];
            for identity in [&no_certificate[..], &outside[..]] {
                let tried = peer(endpoint, identity, &["--expect-refused"]).output().unwrap();
                assert!(
                    tried.status.success(),
                    "{identity:?} was let in: {}",
                    String::from_utf8_lossy(&tried.stderr)
                );
                refusals.push(String::from_utf8_lossy(&tried.stdout).into_owned());
            }
            let rogue_identity = [
                ("--ca", rogue.ca.as_path()),
                ("--cert", rogue.cert.as_path()),
                ("--key", rogue.key.as_path()),
            ];
            let stdout = std::fs::File::create(&rogue_out).unwrap();
            Some(
                peer(endpoint, &rogue_identity, &[])
                    .stdout(stdout)
                    .spawn()
                    .unwrap(),
            )
        });
    assert_eq!(refusals.len(), 2);
    for refused in &refusals {
        assert!(refused.contains("\"refused\""), "{refused}");
    }
    // The fleet's rogue watched the robot (any machine of the fleet may subscribe) and put its
    // 12 messages, each refused by access control before the bridge parsed it, by name.
    let put = std::fs::read_to_string(&rogue_out).unwrap().lines().count();
    assert_eq!(put, 12);
    let (here, there) = (predictions_of(&local), predictions_of(&far));
    assert!(here.len() > 50, "{} predictions", here.len());
    assert_eq!(there, here);
    assert_far_report_is_the_robots(&local, &far);
    assert!(
        stderr
            .lines()
            .any(|line| line.starts_with("bridge: access control refused ")
                && line.contains("+CertCommonName(rogue-1)+Transport(Tls)+")
                && line.contains(&format!(" may not Put (ingress) on terrain/{robot}/predictions;"))),
        "{stderr}"
    );
    let refused: u64 = stderr
        .split_once(" refused (")
        .and_then(|(before, _)| before.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_default();
    assert!(
        refused >= 12 && stderr.contains(&format!("; {refused} refused ({refused} access_control); ")),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_subscriber_that_stalls_costs_the_other_subscribers_of_the_robot_nothing() {
    let python = e2e::clients_python();
    let dir = scratch("zenoh-stalled");
    let robot = format!("e2estalled{}", std::process::id());
    // Every tick's readings too: what backs up behind a stalled link grows fastest.
    let (mut receiver, config, endpoints) = far_receiver(&dir, &robot, "30", Some(1));
    let prefix = unique_prefix("zenohstalled");
    let _cleanup = RunFiles(prefix.clone());
    let local = dir.join("local");
    let stalled_out = dir.join("stalled.txt");
    let _stalled = KilledOnDrop(
        std::process::Command::new(&python)
            .arg(repository().join("tests/python/stalled_subscriber.py"))
            .args([robot.as_str(), endpoints.as_str()])
            .stdout(std::fs::File::create(&stalled_out).unwrap())
            .spawn()
            .unwrap(),
    );
    let args = [
        "--config",
        config.to_str().unwrap(),
        "--out",
        local.to_str().unwrap(),
    ];
    let stderr = run_to_completion(&prefix, &[&ROGUE_TOUR[..], &args[..]].concat());
    let status = receiver.wait(Duration::from_secs(30));
    assert!(status.success(), "{}", receiver.stderr_text());
    assert_eq!(std::fs::read_to_string(&stalled_out).unwrap(), "stalled\n");
    let far = dir.join("far");
    let (here, there) = (predictions_of(&local), predictions_of(&far));
    assert!(here.len() > 50, "{} predictions", here.len());
    assert_eq!(there, here);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(far.join("receive.json")).unwrap()).unwrap();
    let health = &summary["last_health"];
    assert_eq!(
        (
            &summary["lost"],
            &summary["samples_lost"],
            &health["dropped"],
            &health["samples_dropped"]
        ),
        (&0.into(), &0.into(), &0.into(), &0.into()),
        "{summary}\n{stderr}"
    );
    assert!(
        health["samples_forwarded"].as_u64().unwrap() > 10_000,
        "{summary}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
