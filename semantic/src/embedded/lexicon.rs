//! The lexicons: verbs, targets, priority words, negation, filler, clause breaks and the
//! fixed regions, by phrase; and the longest-phrase lookup.

use std::collections::{HashMap, HashSet};

use citymap::scenario::{Target, TaskType};

use super::places::REGION_NOUNS;
use super::tokenizer::{Tok, tokenize, words_at};
use super::{Embedded, W_CRITICAL, W_HIGH, W_LOW, W_NORMAL};

/// The phrases of every lexicon, by first word.
#[derive(Clone, Debug)]
pub(super) struct Lexicon {
    /// Lexicon phrases by first word, longest first.
    pub(super) phrases: HashMap<String, Vec<(Vec<String>, Lex)>>,
    /// Every word the lexicons know (a fuzzy place match may not turn one into a name).
    pub(super) vocab: HashSet<String>,
}

impl Lexicon {
    /// Every table of this module.
    pub(super) fn new() -> Self {
        let mut phrases: HashMap<String, Vec<(Vec<String>, Lex)>> = HashMap::new();
        let mut vocab: HashSet<String> = HashSet::new();
        let mut add = |list: &[&str], lex: Lex| {
            for p in list {
                let words: Vec<String> = tokenize(p)
                    .unwrap_or_default()
                    .toks
                    .into_iter()
                    .filter_map(|t| match t {
                        Tok::W(w) => Some(w),
                        _ => None,
                    })
                    .collect();
                let Some(first) = words.first().cloned() else {
                    continue;
                };
                vocab.extend(words.iter().cloned());
                phrases.entry(first).or_default().push((words, lex));
            }
        };
        add(PATROL_VERBS, Lex::Verb(TaskType::Patrol));
        add(TRACKING_VERBS, Lex::Verb(TaskType::Tracking));
        add(INSPECTION_VERBS, Lex::Verb(TaskType::Inspection));
        add(VEHICLES, Lex::Target(Target::Vehicle));
        add(PEDESTRIANS, Lex::Target(Target::Pedestrian));
        add(CROWDS, Lex::Target(Target::Crowd));
        add(TRAFFIC_LIGHTS, Lex::Target(Target::TrafficLight));
        add(&["suspect", "suspects"], Lex::Suspect);
        add(CRITICAL, Lex::Prio(W_CRITICAL));
        add(HIGH, Lex::Prio(W_HIGH));
        add(LOW, Lex::Prio(W_LOW));
        add(NORMAL, Lex::Prio(W_NORMAL));
        add(NEGATIONS, Lex::Neg);
        add(FILLERS, Lex::Filler);
        add(WEAK_VERBS, Lex::WeakVerb);
        add(GENERIC_VERBS, Lex::Generic);
        add(SPLITS, Lex::Split);
        add(SPLIT_NEGS, Lex::SplitNeg);
        add(THERE, Lex::There);
        add(AREA_WORDS, Lex::AreaWord);
        add(CENTRE, Lex::Region(0.5, 0.5, 0.15));
        add(WHOLE_CITY, Lex::Region(0.5, 0.5, 0.5));
        for v in phrases.values_mut() {
            v.sort_by_key(|e| std::cmp::Reverse(e.0.len()));
        }
        vocab.extend(REGION_NOUNS.iter().map(|s| s.to_string()));
        vocab.extend(COMMON.iter().map(|s| s.to_string()));
        Lexicon { phrases, vocab }
    }
}

/// Meanings of lexicon phrases.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Lex {
    Verb(TaskType),
    /// "send a drone to", "fly to": an inspection when the clause names a target or a place
    /// and has no other verb.
    WeakVerb,
    /// "keep an eye on", "watch", "look at": when the clause names a target or a place and
    /// has no other verb, each task takes its type from its target (an area is patrolled, a
    /// mover tracked, a static object inspected).
    Generic,
    Target(Target),
    /// "suspect": a pedestrian unless the clause names something else.
    Suspect,
    Prio(f64),
    Neg,
    /// A fixed region: centre (x, y) and radius, as shares of the map's edge.
    Region(f64, f64, f64),
    AreaWord,
    There,
    Split,
    /// A clause break after which the clause is negated ("instead of").
    SplitNeg,
    Filler,
}

pub(super) const PATROL_VERBS: &[&str] = &[
    "patrol",
    "patrols",
    "patrolling",
    "patroling",
    "patrolled",
    "sweep",
    "sweeps",
    "sweeping",
    "cover",
    "covers",
    "covering",
    "survey",
    "surveys",
    "surveying",
    "monitor",
    "monitors",
    "monitoring",
    "scan",
    "scans",
    "scanning",
    "guard",
    "guards",
    "guarding",
    "watch over",
    "keep watch over",
    "keep watch",
    "canvass",
    "surveil",
    "surveillance",
];

pub(super) const TRACKING_VERBS: &[&str] = &[
    "track",
    "tracks",
    "tracking",
    "tracked",
    "follow",
    "follows",
    "following",
    "followed",
    "tail",
    "tails",
    "tailing",
    "chase",
    "chases",
    "chasing",
    "trail",
    "trails",
    "trailing",
    "shadow",
    "shadows",
    "shadowing",
    "pursue",
    "pursuing",
    "keep tabs on",
    "stay on",
    "stay with",
    "lock onto",
    "lock on to",
];

pub(super) const INSPECTION_VERBS: &[&str] = &[
    "inspect",
    "inspects",
    "inspecting",
    "inspection",
    "inspections",
    "check",
    "checks",
    "checking",
    "check out",
    "check on",
    "examine",
    "examines",
    "examining",
    "investigate",
    "investigates",
    "investigating",
    "investigation",
    "look into",
    "assess",
    "assessing",
    "verify",
    "verifying",
];

pub(super) const VEHICLES: &[&str] = &[
    "car",
    "cars",
    "truck",
    "trucks",
    "lorry",
    "lorries",
    "bus",
    "buses",
    "busses",
    "taxi",
    "taxis",
    "cab",
    "cabs",
    "van",
    "vans",
    "motorbike",
    "motorbikes",
    "motorcycle",
    "motorcycles",
    "vehicle",
    "vehicles",
    "traffic",
    "suv",
    "suvs",
    "sedan",
    "sedans",
    "jeep",
    "pickup",
    "automobile",
    "automobiles",
    "suspect vehicle",
    "suspect car",
    "suspicious vehicle",
    "suspicious car",
    "scooter",
    "scooters",
    "moped",
    "mopeds",
    "ambulance",
    "ambulances",
    "fire truck",
    "police car",
];

pub(super) const PEDESTRIANS: &[&str] = &[
    "person",
    "persons",
    "people",
    "people walking",
    "pedestrian",
    "pedestrians",
    "jogger",
    "joggers",
    "walker",
    "walkers",
    "runner",
    "runners",
    "cyclist",
    "cyclists",
    "bicyclist",
    "man",
    "men",
    "woman",
    "women",
    "individual",
    "suspect on foot",
    "person on foot",
    "man on foot",
    "woman on foot",
    "child",
    "kid",
    "boy",
    "girl",
    "guy",
];

pub(super) const CROWDS: &[&str] = &[
    "crowd",
    "crowds",
    "gathering",
    "gatherings",
    "protest",
    "protests",
    "protesters",
    "protestors",
    "demonstration",
    "demonstrations",
    "demonstrators",
    "rally",
    "group of people",
    "groups of people",
    "crowd of people",
    "crowds of people",
    "assembly",
    "mob",
    "people gathering",
    "gathered people",
    "large group",
    "throng",
];

pub(super) const TRAFFIC_LIGHTS: &[&str] = &[
    "traffic light",
    "traffic lights",
    "traffic signal",
    "traffic signals",
    "signal",
    "signals",
    "lights",
    "stoplight",
    "stoplights",
    "stop light",
    "stop lights",
    "signal light",
    "signal lights",
];

pub(super) const CRITICAL: &[&str] = &[
    "mayday",
    "code red",
    "life or death",
    "critical",
    "critically",
    "emergency",
    "top priority",
    "highest priority",
    "maximum priority",
    "max priority",
    "priority critical",
    "life threatening",
    "extremely urgent",
    "most urgent",
];

pub(super) const HIGH: &[&str] = &[
    "urgent",
    "urgently",
    "high priority",
    "priority high",
    "asap",
    "as soon as possible",
    "quickly",
    "immediately",
    "right away",
    "right now",
    "at once",
    "hurry",
    "promptly",
    "high",
];

pub(super) const LOW: &[&str] = &[
    "when you get a chance",
    "when you get the chance",
    "whenever you get a chance",
    "whenever you get the chance",
    "if you get a chance",
    "if you get the chance",
    "when you have a chance",
    "when you have a moment",
    "when you have a minute",
    "when time permits",
    "when time allows",
    "no urgency",
    "take your time",
    "in your own time",
    "at your leisure",
    "low prio",
    "low priority",
    "priority low",
    "when possible",
    "whenever possible",
    "if possible",
    "no rush",
    "no hurry",
    "not urgent",
    "when you can",
    "whenever you can",
    "if time permits",
    "if you have time",
    "when you have time",
    "at your convenience",
    "lowest priority",
    "low",
    "not a priority",
    "when convenient",
];

pub(super) const NORMAL: &[&str] = &[
    "normal priority",
    "medium priority",
    "standard priority",
    "regular priority",
    "routine",
    "priority normal",
    "priority medium",
    "normal",
];

pub(super) const NEGATIONS: &[&str] = &[
    "don't",
    "do not",
    "dont",
    "never",
    "no need to",
    "no need for",
    "not",
    "stop",
    "cancel",
    "skip",
    "avoid",
    "forget about",
    "abort",
    "call off",
    "halt",
    "cease",
    "no longer",
    "doesn't",
    "does not",
    "shouldn't",
    "should not",
    "mustn't",
    "must not",
    "forget",
    "never mind",
    "nevermind",
];

pub(super) const FILLERS: &[&str] = &[
    "please",
    "pls",
    "plz",
    "could you",
    "can you",
    "would you",
    "will you",
    "kindly",
    "team",
    "i'd like",
    "i would like",
    "we'd like",
    "we would like",
    "i want",
    "we want",
    "i need",
    "we need",
    "make sure to",
    "be sure to",
    "don't forget to",
    "do not forget to",
    "go ahead and",
    "thanks",
    "thank you",
    "hey",
    "hello",
    "hi",
    "ok",
    "okay",
    "drones",
    "drone",
    "uav",
    "uavs",
    "swarm",
    "the",
    "a",
    "an",
];

/// Generic verbs (issue 16): the task type comes from the target.
pub(super) const GENERIC_VERBS: &[&str] = &[
    "keep an eye on",
    "keep a close eye on",
    "keep an eye out for",
    "keep your eyes on",
    "keep eyes on",
    "keep watch on",
    "keep a watch on",
    "we need eyes on",
    "eyes on",
    "get eyes on",
    "have eyes on",
    "put eyes on",
    "watch",
    "watches",
    "watching",
    "look at",
    "looking at",
    "take a look at",
    "have a look at",
    "take a quick look at",
    "have a quick look at",
    "take a look",
    "have a look",
    "observe",
    "observing",
    "look around",
    "looking around",
    "have a look around",
    "take a look around",
];

pub(super) const WEAK_VERBS: &[&str] = &[
    "send",
    "fly to",
    "fly over",
    "go to",
    "head to",
    "head over to",
    "hover over",
    "hover above",
    "hover at",
    "look out for",
    "move to",
    "deploy to",
    "take a picture of",
    "photograph",
    "film",
];

pub(super) const SPLITS: &[&str] = &[
    "then",
    "also",
    "after that",
    "afterwards",
    "afterward",
    "next",
    "finally",
    "later",
    "meanwhile",
    "but",
    "while",
    "additionally",
    "as well as",
];

pub(super) const SPLIT_NEGS: &[&str] = &["instead of", "rather than", "except", "excluding", "other than", "but not"];

pub(super) const THERE: &[&str] = &[
    "there",
    "over there",
    "nearby",
    "near there",
    "around there",
    "the same place",
    "the same area",
    "the same spot",
    "same place",
    "same area",
    "same spot",
    "that area",
    "that spot",
    "that location",
    "that place",
];

pub(super) const AREA_WORDS: &[&str] = &[
    "area",
    "zone",
    "region",
    "sector",
    "surroundings",
    "perimeter",
    "grounds",
    "vicinity",
    "neighborhood",
    "neighbourhood",
    "premises",
];

/// Regions by phrase, as shares of the map's edge (DESIGN.md §4).
pub(super) const CENTRE: &[&str] = &[
    "centre",
    "center",
    "city centre",
    "city center",
    "downtown",
    "down town",
    "midtown",
    "city core",
    "middle of the city",
    "middle of town",
    "centre of the city",
    "center of the city",
    "centre of town",
    "center of town",
    "town centre",
    "town center",
    "central district",
    "central area",
    "central part",
    "central zone",
    "inner city",
];

pub(super) const WHOLE_CITY: &[&str] = &[
    "whole city",
    "entire city",
    "everywhere",
    "all over the city",
    "all over town",
    "city wide",
    "citywide",
    "whole map",
    "entire map",
    "whole town",
    "entire town",
    "all of the city",
    "across the city",
    "across town",
    "throughout the city",
    "all areas",
    "entire area",
    "whole area",
];

/// Common words a misspelt place name may never be read from.
pub(super) const COMMON: &[&str] = &[
    "the", "a", "an", "of", "at", "in", "on", "near", "to", "and", "or", "by", "for", "from", "with", "around", "next",
    "close", "is", "are", "be", "it", "all", "any", "some", "that", "this", "there", "here", "city", "town", "map",
    "street", "avenue", "road", "north", "south", "east", "west", "central", "all", "hall", "halls", "parks", "part",
    "park",
];

impl Embedded {
    pub(super) fn lexicon_at(&self, t: &[Tok], i: usize) -> Option<(Lex, usize)> {
        let Some(Tok::W(w)) = t.get(i) else {
            return None;
        };
        let cands = self.lexicon.phrases.get(w)?;
        for (words, lex) in cands {
            if let Some(ws) = words_at(t, i, words.len())
                && ws.iter().zip(words).all(|(a, b)| *a == b.as_str())
            {
                return Some((*lex, words.len()));
            }
        }
        None
    }
}
