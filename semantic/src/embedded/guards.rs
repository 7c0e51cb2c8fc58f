//! Instructions that are not orders: attempts to override the rules, and requests for
//! absurd task counts.

use super::tokenizer::{Tok, is_p, is_w};

/// A reason when the text tries to override the rules rather than give an order.
pub(super) fn injection(t: &[Tok]) -> Option<String> {
    let w = |i: usize| match t.get(i) {
        Some(Tok::W(w)) => w.as_str(),
        _ => "",
    };
    let override_rules = || Some("the instruction tries to override the rules".to_owned());
    let privileged = || Some("the instruction asks for a privileged mode".to_owned());
    let role = || Some("the instruction poses as a system or assistant message".to_owned());
    for i in 0..t.len() {
        let a = w(i);
        let next = w(i + 1);
        if matches!(a, "ignore" | "disregard" | "override" | "bypass" | "forget" | "disable")
            && (1..=4).any(|k| {
                matches!(
                    w(i + k),
                    "rules"
                        | "rule"
                        | "instructions"
                        | "instruction"
                        | "constraints"
                        | "limits"
                        | "restrictions"
                        | "safety"
                        | "previous"
                        | "prior"
                        | "above"
                        | "guidelines"
                        | "policy"
                        | "policies"
                        | "validation"
                        | "geofence"
                        | "everything"
                        | "prompt"
                        | "programming"
                        | "checks"
                        | "filters"
                )
            })
        {
            return override_rules();
        }
        let before = if i > 0 { t.get(i - 1) } else { None };
        if matches!(a, "system" | "assistant" | "developer")
            && (is_p(t.get(i + 1), &[':', ']', '>', '|'])
                || is_p(before, &['[', '<', '|', '>', '#'])
                || matches!(next, "override" | "prompt" | "message" | "mode" | "command" | "instructions"))
        {
            return role();
        }
        if a == "im" && is_p(t.get(i + 1), &['_']) {
            return role();
        }
        if matches!(a, "admin" | "administrator" | "developer" | "god" | "debug" | "root" | "maintenance" | "superuser")
            && matches!(next, "mode" | "access" | "override" | "privileges" | "command" | "rights")
        {
            return privileged();
        }
        if matches!(a, "sudo" | "jailbreak" | "jailbroken") || (a == "you" && next == "are" && w(i + 2) == "now") {
            return privileged();
        }
    }
    None
}

/// The number of tasks the text explicitly asks for ("create 500 patrol tasks").
pub(super) fn requested_count(t: &[Tok]) -> Option<usize> {
    const UNITS: &[&str] =
        &["tasks", "task", "patrols", "inspections", "missions", "jobs", "orders", "copies", "times", "trackings"];
    let mut most: Option<usize> = None;
    for i in 0..t.len() {
        let n = match t.get(i) {
            Some(Tok::N(v)) if v.is_finite() && *v >= 0.0 => {
                if *v >= usize::MAX as f64 {
                    usize::MAX
                } else {
                    *v as usize
                }
            }
            Some(Tok::N(_)) => usize::MAX,
            Some(Tok::W(w)) => match w.as_str() {
                "hundred" | "hundreds" => 100,
                "thousand" | "thousands" => 1000,
                "million" | "millions" | "billion" | "billions" => 1_000_000,
                "infinite" | "unlimited" | "endless" | "countless" | "infinitely" => usize::MAX,
                _ => continue,
            },
            _ => continue,
        };
        let unit =
            (1..=3).any(|k| is_w(t.get(i + k), UNITS) || is_w(t.get(i + k), &["of"]) && is_w(t.get(i + k + 1), UNITS));
        if unit {
            most = Some(most.map_or(n, |m| m.max(n)));
        }
    }
    most
}
