//! Named places the city does not have (issue 16). A place that is named but not found is bad
//! input: the instruction is rejected with the name, never sent to the map centre or to the
//! part of the name that matched. Only an instruction that names no place takes the
//! whole-city default.
//!
//! After the gazetteer has had its try (exact names, aliases, misspellings, intersections,
//! roads, regions, relative places), what is left is checked for:
//! 1. **a road that does not exist**: a name followed by a road word (`Chestnut Street`,
//!    `14th Avenue`, `Main St`, `Elm Boulevard`); a lower-case word after "the" is a
//!    description, not a name (`the main road`);
//! 2. **an intersection with a road that does not exist** written without road words
//!    (`Oak & 14th`, `Main & 3rd`, `11th and Oak`);
//! 3. **a kind of place this city has none of** (`the Opera House`, `the old Mausoleum`,
//!    `Broadway`, `the airport`), also right after a real name (`the Harbour Bridge` is not the
//!    Harbor Market); not when the noun is only described by a place that follows (`the
//!    warehouse at (300, 400)`, `the house on Oak Street`);
//! 4. **a name written as one** (capital, then lower case) after a word that introduces a place
//!    (`near the Grand Terminal`, `at Lincoln Square`), right after a patrol, inspection or
//!    generic verb (`patrol Chinatown`; not a tracking verb: `follow Bob`), before a place word
//!    (`Riverside Area`), or right before a real landmark's name (`the Science Museum`). Not
//!    when most of the instruction's words are capitalised;
//! 5. **a district the city does not have** (`the Riverside district`, `the business quarter`);
//!    the DESIGN.md §4 regions are found before (`the central district`, `the NW district`);
//! 6. **a misspelling too far from the name** to resolve, after a word that introduces a place:
//!    a word of 5 letters or more within 2 edits (as written or as it sounds) of a word of a
//!    real name (`near the genrl hospitle`).

use citymap::scenario::TaskType;

use super::Embedded;
use super::clauses::Sym;
use super::lexicon::Lex;
use super::places::{LocKind, damerau, phonetic};
use super::tokenizer::{Tok, Tokens};

/// Kinds of place this city does not have, and famous names of places it does not have:
/// naming one names a place off the map.
pub(super) const PLACE_NOUNS: &[&str] = &[
    "airport",
    "airfield",
    "airbase",
    "mall",
    "beach",
    "bridge",
    "tower",
    "school",
    "college",
    "academy",
    "church",
    "chapel",
    "cathedral",
    "zoo",
    "aquarium",
    "castle",
    "fort",
    "fortress",
    "lake",
    "pond",
    "river",
    "canal",
    "mountain",
    "hill",
    "forest",
    "village",
    "island",
    "pier",
    "wharf",
    "marina",
    "port",
    "dock",
    "docks",
    "factory",
    "warehouse",
    "depot",
    "terminal",
    "library",
    "hotel",
    "motel",
    "casino",
    "temple",
    "mosque",
    "synagogue",
    "cemetery",
    "graveyard",
    "mausoleum",
    "mill",
    "windmill",
    "farm",
    "barn",
    "monument",
    "memorial",
    "statue",
    "fountain",
    "prison",
    "jail",
    "courthouse",
    "embassy",
    "consulate",
    "palace",
    "capitol",
    "opera",
    "theater",
    "theatre",
    "cinema",
    "gallery",
    "plaza",
    "square",
    "lighthouse",
    "seaport",
    "skyscraper",
    "observatory",
    "planetarium",
    "supermarket",
    "refinery",
    "reservoir",
    "dam",
    "volcano",
    "desert",
    "highway",
    "freeway",
    "motorway",
    "expressway",
    "interstate",
    "turnpike",
    "parkway",
    "broadway",
    "moon",
    "mars",
    "paris",
    "london",
    "tokyo",
    "berlin",
    "moscow",
    "beijing",
    "sydney",
    "springfield",
    "gotham",
    "metropolis",
    "atlantis",
    "narnia",
];

/// Words that introduce a place ("near the …", "at …").
const PLACE_PREPS: &[&str] = &[
    "near", "at", "outside", "by", "around", "behind", "beside", "to", "from", "past", "toward", "towards", "opposite",
    "leaving", "entering", "on", "along", "in", "inside", "within", "across", "into", "over", "of", "between",
];

/// Road words after a name ("Chestnut Street").
const ROAD_WORDS: &[&str] =
    &["street", "streets", "st", "str", "avenue", "ave", "av", "road", "rd", "boulevard", "blvd", "lane"];

/// Words before a road word that describe a road rather than name one ("the same street").
const NOT_NAMES: &[&str] = &[
    "this", "that", "these", "those", "same", "each", "every", "any", "some", "one", "side", "busy", "empty", "next",
    "nearest", "closest", "other", "whole", "entire", "long", "narrow", "wide", "quiet", "dark", "my", "our", "your",
    "its", "their", "his", "her", "which", "what", "whose", "cross", "back", "local", "nearby", "adjacent", "parallel",
    "big", "small", "major", "minor", "two", "both", "either", "neither", "no",
];

/// Words that end a place's name after a place noun or a name ("Opera House").
const HEAD_WORDS: &[&str] = &[
    "house", "hall", "building", "centre", "center", "garden", "gardens", "station", "market", "park", "museum",
    "stadium", "tower", "bridge", "street", "avenue", "road",
];

/// Words after a name that make it a district ("the Riverside district").
const DISTRICT_WORDS: &[&str] =
    &["district", "districts", "quarter", "neighborhood", "neighbourhood", "borough", "suburb"];

/// Words after a capitalised name that make it a place ("Riverside Area").
const AREA_NOUNS: &[&str] = &["area", "zone", "sector", "square", "plaza", "gardens", "heights", "hill", "valley"];

/// Capitalised words that are not places ("at Noon", "on Monday").
const NOT_PLACES: &[&str] = &[
    "monday",
    "tuesday",
    "wednesday",
    "thursday",
    "friday",
    "saturday",
    "sunday",
    "january",
    "february",
    "march",
    "april",
    "may",
    "june",
    "july",
    "august",
    "september",
    "october",
    "november",
    "december",
    "noon",
    "midnight",
    "tonight",
    "today",
    "tomorrow",
    "now",
    "once",
    "jacket",
    "coat",
    "shirt",
    "hat",
    "cap",
    "hoodie",
    "dress",
    "uniform",
    "vest",
    "car",
    "van",
    "truck",
];

impl Embedded {
    /// The first place `syms` name that this city does not have, quoted as written, or
    /// `None` (see the module documentation for the rules). `starts[k]` is the index of the
    /// first token of `syms[k]` in `toks`.
    pub(super) fn unknown_place(&self, toks: &Tokens, syms: &[Sym], starts: &[usize]) -> Option<String> {
        let sut = Scan { parser: self, toks, syms, starts, mostly_caps: mostly_capitalised(toks) };
        (0..syms.len()).find_map(|k| {
            let w = sut.word(k)?;
            sut.road(k, w)
                .or_else(|| sut.intersection(k, w))
                .or_else(|| sut.place_noun(k, w))
                .or_else(|| sut.misspelling(k, w))
                .or_else(|| sut.district(k, w))
                .or_else(|| sut.name(k, w))
        })
    }
}

/// One instruction's symbols, scanned for unknown places: each rule of the module
/// documentation is a method that gives the quoted name found at symbol `k` (a word `w`).
struct Scan<'a> {
    parser: &'a Embedded,
    toks: &'a Tokens,
    syms: &'a [Sym],
    starts: &'a [usize],
    mostly_caps: bool,
}

impl Scan<'_> {
    /// Index just after the last token of symbol `k`.
    fn end(&self, k: usize) -> usize {
        self.starts.get(k + 1).copied().unwrap_or(self.toks.toks.len())
    }

    /// Symbols `a..=b` as written.
    fn quote(&self, a: usize, b: usize) -> Option<String> {
        Some(self.toks.text(self.starts.get(a).copied().unwrap_or(0), self.end(b)))
    }

    fn word(&self, k: usize) -> Option<&str> {
        match self.syms.get(k) {
            Some(Sym::Word(w)) => Some(w.as_str()),
            _ => None,
        }
    }

    fn title(&self, k: usize) -> bool {
        self.starts.get(k).is_some_and(|&i| self.toks.title_case(i))
    }

    fn the_before(&self, k: usize) -> bool {
        k > 0
            && matches!(self.syms.get(k - 1), Some(Sym::Lex(Lex::Filler)))
            && self.starts.get(k - 1).is_some_and(|&i| matches!(self.toks.toks.get(i), Some(Tok::W(w)) if w == "the"))
    }

    fn known_road(&self, w: &str) -> bool {
        self.parser.places.avenues.iter().chain(&self.parser.places.streets).any(|r| r.core == w)
    }

    /// A word that may be (part of) a name: not a word the lexicons know, not a description.
    fn name_like(&self, w: &str) -> bool {
        !self.parser.lexicon.vocab.contains(w)
            && !NOT_NAMES.contains(&w)
            && !self.known_road(w)
            && w.chars().any(char::is_alphabetic)
    }

    fn landmark_at(&self, k: usize) -> bool {
        matches!(self.syms.get(k), Some(Sym::Loc(l)) if l.kind == LocKind::Landmark)
    }

    /// Rule 1: a road that does not exist.
    fn road(&self, k: usize, w: &str) -> Option<String> {
        let next = self.word(k + 1)?;
        let road_word = ROAD_WORDS.contains(&next)
            || self.parser.is_street_word(self.toks.toks.get(self.end(k)))
            || self.parser.is_avenue_word(self.toks.toks.get(self.end(k)));
        let name = ordinal(w) || self.name_like(w) || self.known_road(w);
        let description = self.the_before(k) && !self.title(k) && !ordinal(w) && !self.known_road(w);
        (road_word && name && !description).then(|| self.quote(k, k + 1)).flatten()
    }

    /// Rule 2: an intersection with a road that does not exist.
    fn intersection(&self, k: usize, w: &str) -> Option<String> {
        let other = self.word(k + 2)?;
        let amp = matches!(self.syms.get(k + 1), Some(Sym::Punct('&' | '/')));
        let and = self.word(k + 1) == Some("and") && (ordinal(w) || ordinal(other));
        let roadish = |x: &str| ordinal(x) || self.known_road(x);
        let side = |x: &str| roadish(x) || self.name_like(x);
        ((amp || and) && (roadish(w) || roadish(other)) && side(w) && side(other))
            .then(|| self.quote(k, k + 2))
            .flatten()
    }

    /// Rule 3: a kind of place this city has none of.
    fn place_noun(&self, k: usize, w: &str) -> Option<String> {
        if !place_noun(w) || described_by_a_place(self.syms, k) {
            return None;
        }
        let mut a = k;
        while a > 0
            && a + 3 > k
            && match self.syms.get(a - 1) {
                Some(Sym::Word(p)) => {
                    !PLACE_PREPS.contains(&p.as_str()) && !NOT_NAMES.contains(&p.as_str()) && p != "and"
                }
                Some(Sym::Loc(l)) => l.kind == LocKind::Landmark,
                _ => false,
            }
        {
            a -= 1;
        }
        let mut b = k;
        while self
            .word(b + 1)
            .is_some_and(|n| place_noun(n) || HEAD_WORDS.contains(&n) || (self.title(b + 1) && self.name_like(n)))
        {
            b += 1;
        }
        self.quote(a, b)
    }

    /// Rule 6: a misspelling too far from the name (not when a real name follows it: "genrl
    /// hospitel" is General Hospital).
    fn misspelling(&self, k: usize, w: &str) -> Option<String> {
        if !self.parser.near_miss(w) || !after_place_word(self.syms, k) || self.landmark_at(k + 1) {
            return None;
        }
        let mut b = k;
        while self.word(b + 1).is_some_and(|n| self.name_like(n) || self.parser.near_miss(n)) {
            b += 1;
        }
        self.quote(k, b)
    }

    /// Rule 5: a district the city does not have ("the Riverside district").
    fn district(&self, k: usize, w: &str) -> Option<String> {
        let district = self.word(k + 1).is_some_and(|d| DISTRICT_WORDS.contains(&d));
        (self.name_like(w) && district).then(|| self.quote(k, k + 1)).flatten()
    }

    /// Rule 4: a name written as one.
    fn name(&self, k: usize, w: &str) -> Option<String> {
        if self.mostly_caps || !self.title(k) || !self.name_like(w) || w == "i" || NOT_PLACES.contains(&w) {
            return None;
        }
        let mut p = k;
        let mut steps = 0;
        while p > 0 && steps < 3 {
            match self.syms.get(p - 1) {
                Some(Sym::Lex(Lex::Filler)) => {}
                Some(Sym::Word(x)) if self.title(p - 1) || !PLACE_PREPS.contains(&x.as_str()) => {}
                _ => break,
            }
            p -= 1;
            steps += 1;
        }
        let after_prep = p > 0 && self.word(p - 1).is_some_and(|x| PLACE_PREPS.contains(&x));
        // Right after a verb whose object is a place ("Patrol Chinatown"; not "follow Bob").
        let after_place_verb = p > 0
            && matches!(
                self.syms.get(p - 1),
                Some(Sym::Lex(Lex::Verb(TaskType::Patrol | TaskType::Inspection) | Lex::Generic | Lex::WeakVerb))
            );
        let introduced = self.the_before(k)
            || after_place_verb
            || k.checked_sub(1).and_then(|j| self.word(j)).is_some_and(|x| PLACE_PREPS.contains(&x));
        let before_landmark = introduced && self.landmark_at(k + 1);
        let before_place_word = self.word(k + 1).is_some_and(|n| HEAD_WORDS.contains(&n) || AREA_NOUNS.contains(&n));
        if !(after_prep || before_landmark || after_place_verb || before_place_word) {
            return None;
        }
        let mut b = k;
        while (self.word(b + 1).is_some() && self.title(b + 1))
            || (before_landmark && b == k && matches!(self.syms.get(b + 1), Some(Sym::Loc(_))))
        {
            b += 1;
        }
        self.quote(k, b)
    }
}

/// `w` is a road ordinal ("14th").
fn ordinal(w: &str) -> bool {
    w.len() > 2
        && w.chars().next().is_some_and(|c| c.is_ascii_digit())
        && matches!(w.get(w.len() - 2..), Some("st" | "nd" | "rd" | "th"))
}

/// `w` (or its singular) is a kind of place this city has none of.
fn place_noun(w: &str) -> bool {
    PLACE_NOUNS.contains(&w) || w.strip_suffix('s').is_some_and(|s| PLACE_NOUNS.contains(&s))
}

impl Embedded {
    /// `w` is close to a word of a real name without being it or a word the lexicons know.
    fn near_miss(&self, w: &str) -> bool {
        let c: Vec<char> = w.chars().collect();
        if c.len() < 5 || !c.iter().all(|x| x.is_alphabetic()) || self.lexicon.vocab.contains(w) {
            return false;
        }
        let sound = phonetic(&c);
        self.places.name_words.iter().any(|n| {
            let plural = c.len() == n.len() + 1 && c.starts_with(n) && c.last() == Some(&'s');
            let close =
                |a: &[char], b: &[char]| a.first() == b.first() && a.len().abs_diff(b.len()) <= 2 && damerau(a, b) <= 2;
            !plural && &c != n && (close(&c, n) || close(&sound, &phonetic(n)))
        })
    }
}

/// The word at `k` follows a word that introduces a place, perhaps with "the" and one more
/// word between ("near the old …").
fn after_place_word(syms: &[Sym], k: usize) -> bool {
    let mut j = k;
    let mut other = 0;
    while j > 0 {
        j -= 1;
        match syms.get(j) {
            Some(Sym::Lex(Lex::Filler)) => {}
            Some(Sym::Word(w)) if PLACE_PREPS.contains(&w.as_str()) => return true,
            Some(Sym::Word(_)) if other == 0 => other += 1,
            _ => return false,
        }
    }
    false
}

/// The place noun at `k` is described by a place that follows: "the warehouse at (300, 400)",
/// "the house on Oak Street".
fn described_by_a_place(syms: &[Sym], k: usize) -> bool {
    let mut j = k + 1;
    let mut words = 0;
    while let Some(s) = syms.get(j) {
        match s {
            Sym::Loc(_) => return true,
            Sym::Lex(Lex::Filler) => {}
            Sym::Word(w)
                if words < 2 && matches!(w.as_str(), "at" | "near" | "on" | "by" | "in" | "of" | "next" | "to") =>
            {
                words += 1
            }
            _ => return false,
        }
        j += 1;
    }
    false
}

/// Most words of the instruction after the first start with a capital ("Track The Car Near
/// The Museum", "INSPECT THE CROWD AT CITY HALL"): capitals say nothing about names.
fn mostly_capitalised(toks: &Tokens) -> bool {
    let (mut words, mut caps) = (0usize, 0usize);
    let first = toks.toks.iter().position(|t| matches!(t, Tok::W(_))).map_or(0, |i| i + 1);
    for (t, &(s, e)) in toks.toks.iter().zip(&toks.spans).skip(first) {
        if matches!(t, Tok::W(_)) {
            words += 1;
            if toks
                .orig
                .get(s..e)
                .unwrap_or_default()
                .iter()
                .find(|c| c.is_alphabetic())
                .is_some_and(|c| c.is_uppercase())
            {
                caps += 1;
            }
        }
    }
    words >= 3 && caps * 2 > words
}
