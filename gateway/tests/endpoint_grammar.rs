//! `check` and `run` accept the same MAVLink endpoints: every form the docs show (those with an
//! address filled in with concrete values, and accepted) and a set of refused strings get the
//! same answer from the configuration's validation (what `check` runs) and from the endpoint
//! parser the MAVLink service starts its links with (what `run` and `demo --mavlink` run).
#![allow(clippy::unwrap_used)]

use std::path::Path;

use wipcar_gateway::config::GatewayConfig;
use wipcar_gateway::mavlink::Endpoint;

const DOCS: [&str; 3] = ["../docs/mavlink.md", "../docs/gateway.md", "../README.md"];

/// The endpoint forms written in backticks in the docs (`udpout:HOST:PORT`, `udpin:`, ...).
fn documented_forms() -> Vec<String> {
    let mut forms = Vec::new();
    for doc in DOCS {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(doc);
        let text = std::fs::read_to_string(&path).unwrap();
        for (i, quoted) in text.split('`').enumerate() {
            let kind = quoted.split(':').next().unwrap_or("");
            let looks_like_endpoint = i % 2 == 1
                && quoted.contains(':')
                && !quoted.contains(' ')
                && !quoted.contains("//")
                && !quoted.contains("::")
                && !kind.is_empty()
                && kind.chars().all(|c| c.is_ascii_lowercase());
            if looks_like_endpoint && !forms.iter().any(|f| f == quoted) {
                forms.push(quoted.to_string());
            }
        }
    }
    forms
}

/// A documented form with its placeholders filled in (`udpin:`, `tcpin:`, `serial:` alone stand
/// for the kind, given a concrete address here).
fn concrete(form: &str) -> String {
    let filled = form
        .replace("HOST", "127.0.0.1")
        .replace("PORT", "14550")
        .replace("DEVICE", "/dev/ttyUSB0")
        .replace("BAUD", "57600");
    match filled.as_str() {
        "udpin:" | "tcpin:" => format!("{filled}0.0.0.0:14550"),
        "serial:" => "serial:/dev/ttyUSB0:57600".to_string(),
        _ => filled,
    }
}

fn check_accepts(endpoint: &str) -> Result<(), String> {
    let text = format!(
        "[bus]\ninterface = \"inproc\"\n[dbc]\npath = \"wipcar.dbc\"\n[telemetry]\nmavlink = [{endpoint:?}]\n"
    );
    GatewayConfig::parse(&text, Path::new("endpoints.toml"))
        .map(|_| ())
        .map_err(|e| e.to_string())
}

fn agree(endpoint: &str) -> bool {
    let check = check_accepts(endpoint);
    let run = Endpoint::parse(endpoint);
    assert_eq!(
        check.is_ok(),
        run.is_ok(),
        "`{endpoint}`: check says {check:?}, run says {run:?}"
    );
    run.is_ok()
}

#[test]
fn every_documented_form_gets_the_same_answer_from_check_and_run() {
    let forms = documented_forms();
    for kind in ["udpout:", "udpin:", "tcpin:", "serial:"] {
        assert!(
            forms.iter().any(|f| f.starts_with(kind)),
            "the docs show {kind} ({forms:?})"
        );
    }
    for form in &forms {
        let endpoint = concrete(form);
        let accepted = agree(&endpoint);
        // A form with an address is one to use; a bare `kind:` may be one the docs refuse.
        if form
            .split_once(':')
            .is_some_and(|(_, rest)| !rest.is_empty())
        {
            assert!(accepted, "documented `{form}` ({endpoint}) is refused");
        }
    }
}

#[test]
fn check_and_run_refuse_the_same_strings() {
    for endpoint in [
        "udp:127.0.0.1:14550",
        "tcpout:127.0.0.1:5760",
        "udpbcast:192.168.1.255:14550",
        "udpout:0.0.0.0:14550",
        "udpout:127.0.0.1:0",
        "udpin:127.0.0.1",
        "tcpin:127.0.0.1:99999",
        "serial:/dev/ttyUSB0:fast",
        "serial::57600",
        "serial:/dev/ttyUSB0:0",
        "udpout",
        "",
    ] {
        assert!(!agree(endpoint), "`{endpoint}` is accepted");
    }
    for endpoint in [
        "udpout:",
        "udpin::14551",
        "tcpin:[::1]:5760",
        "udpout:localhost:14550",
    ] {
        assert!(agree(endpoint), "`{endpoint}` is refused");
    }
}
