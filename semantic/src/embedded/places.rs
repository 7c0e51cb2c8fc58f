//! Places: the gazetteer of one city (landmarks, parks and their aliases, roads,
//! intersections) with fuzzy name matching, and the DESIGN.md §4 compass regions.

use std::collections::HashMap;

use citymap::city::{Axis, City, PlaceKind};

use super::Embedded;
use super::tokenizer::{Tok, is_p, is_w, words_at};

/// Shortest one-word alias matched with misspellings ("hospital", "station").
const MIN_FUZZY_ALIAS: usize = 7;

/// Longest window (characters) compared with gazetteer names.
pub(super) const MAX_FUZZY_CHARS: usize = 40;

/// What kind of place a location came from (decides `point` versus `area`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum LocKind {
    Coord,
    Region,
    Landmark,
    Intersection,
    Road,
}

/// A resolved location.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Loc {
    pub(super) x: f64,
    pub(super) y: f64,
    pub(super) r: f64,
    pub(super) kind: LocKind,
}

/// A gazetteer entry for a landmark or park (or an alias of one).
#[derive(Clone, Debug)]
pub(super) struct GazEntry {
    /// The name's words.
    pub(super) words: Vec<String>,
    /// The name without spaces, for fuzzy comparison.
    pub(super) key: String,
    /// Whether misspellings are accepted (canonical names and long one-word aliases).
    pub(super) fuzzy: bool,
    /// `key` as it sounds ([`phonetic`]).
    pub(super) sound: Vec<char>,
    pub(super) loc: Loc,
}

/// The named places of one city.
#[derive(Clone, Debug)]
pub(super) struct Places {
    /// Landmarks, parks and aliases, longest name first.
    pub(super) gazetteer: Vec<GazEntry>,
    pub(super) avenues: Vec<RoadEntry>,
    pub(super) streets: Vec<RoadEntry>,
    pub(super) roads: HashMap<usize, Loc>,
    pub(super) intersections: HashMap<(usize, usize), Loc>,
    /// The words of 5 letters or more of every landmark, park and road name ("station",
    /// "maple"): a word near one that did not resolve is a misspelt name.
    pub(super) name_words: Vec<Vec<char>>,
}

impl Places {
    /// The landmarks, parks (and their aliases), roads and intersections of `city`.
    pub(super) fn new(city: &City) -> Self {
        let mut gazetteer = Vec::new();
        let mut canon: HashMap<String, Loc> = HashMap::new();
        for p in &city.places {
            if matches!(p.kind, PlaceKind::Landmark | PlaceKind::Park) {
                let name = p.name.to_lowercase();
                let loc = Loc { x: p.pos.x, y: p.pos.y, r: p.radius, kind: LocKind::Landmark };
                canon.insert(name.clone(), loc);
                gazetteer.push(gaz(&name, true, loc));
            }
        }
        for (alias, name) in ALIASES {
            if let Some(loc) = canon.get(*name) {
                // A long one-word alias may be misspelt too ("hospitl"); short ones must be
                // exact ("police" is not "polite").
                let fuzzy = !alias.contains(' ') && alias.len() >= MIN_FUZZY_ALIAS;
                gazetteer.push(gaz(alias, fuzzy, *loc));
            }
        }
        // Longer names first, so "fire station" wins over "station".
        gazetteer.sort_by(|a, b| b.words.len().cmp(&a.words.len()).then(b.key.len().cmp(&a.key.len())));

        let mut avenues = Vec::new();
        let mut streets = Vec::new();
        let mut roads = HashMap::new();
        for r in &city.roads {
            let lower = r.name.to_lowercase();
            let core = lower.split_whitespace().next().unwrap_or_default().to_owned();
            let entry = RoadEntry { core, id: r.id };
            match r.axis {
                Axis::NorthSouth => avenues.push(entry),
                Axis::EastWest => streets.push(entry),
            }
            if let Some(p) = city.place(&r.name) {
                roads.insert(r.id, Loc { x: p.pos.x, y: p.pos.y, r: p.radius, kind: LocKind::Road });
            }
        }
        let mut intersections = HashMap::new();
        for it in &city.intersections {
            let r = city.place(&it.name).map_or(20.0, |p| p.radius);
            intersections
                .insert((it.ns_road, it.ew_road), Loc { x: it.pos.x, y: it.pos.y, r, kind: LocKind::Intersection });
        }

        let mut name_words: Vec<Vec<char>> = Vec::new();
        let canon_words = canon.keys().flat_map(|n| n.split_whitespace().map(str::to_owned).collect::<Vec<_>>());
        for w in canon_words.chain(streets.iter().map(|s| s.core.clone())) {
            let w: Vec<char> = w.chars().collect();
            if w.len() >= 5 && !name_words.contains(&w) {
                name_words.push(w);
            }
        }
        name_words.sort();
        Places { gazetteer, avenues, streets, roads, intersections, name_words }
    }
}

pub(super) fn gaz(name: &str, fuzzy: bool, loc: Loc) -> GazEntry {
    let words: Vec<String> = name.split_whitespace().map(str::to_owned).collect();
    let key = words.concat();
    let sound = phonetic(&key.chars().collect::<Vec<_>>());
    GazEntry { words, key, fuzzy, sound, loc }
}

/// One named road: its core word ("5th", "oak") and its id.
#[derive(Clone, Debug)]
pub(super) struct RoadEntry {
    pub(super) core: String,
    pub(super) id: usize,
}

/// Nouns that may follow a compass direction.
pub(super) const REGION_NOUNS: &[&str] = &[
    "quadrant",
    "quadrants",
    "corner",
    "corners",
    "district",
    "districts",
    "part",
    "parts",
    "side",
    "sides",
    "half",
    "halves",
    "section",
    "sections",
    "area",
    "areas",
    "zone",
    "zones",
    "region",
    "regions",
    "sector",
    "sectors",
    "end",
    "edge",
    "quarter",
    "neighborhood",
    "neighbourhood",
];

/// Aliases of the default landmarks (used only when the canonical name exists in the city).
pub(super) const ALIASES: &[(&str, &str)] = &[
    ("town hall", "city hall"),
    ("hospital", "general hospital"),
    ("the hospital", "general hospital"),
    ("train station", "central station"),
    ("railway station", "central station"),
    ("railroad station", "central station"),
    ("station", "central station"),
    ("police headquarters", "police hq"),
    ("police station", "police hq"),
    ("police", "police hq"),
    ("harbor", "harbor market"),
    ("market", "harbor market"),
    ("harbor markets", "harbor market"),
    ("campus", "university"),
    ("arena", "stadium"),
    ("park", "central park"),
    ("fire department", "fire station"),
    ("firehouse", "fire station"),
    ("fire hall", "fire station"),
];

/// How far "north of <place>" moves the place when no distance is written (m).
pub(super) const RELATIVE_DEFAULT_M: f64 = 100.0;

/// Metres per unit for a distance unit word ("m", "metres", "km", "yards", "feet").
fn metres_per(t: Option<&Tok>) -> Option<f64> {
    match t {
        Some(Tok::W(w)) => match w.as_str() {
            "m" | "metre" | "metres" | "meter" | "meters" | "mtr" | "mtrs" => Some(1.0),
            "km" | "kilometre" | "kilometres" | "kilometer" | "kilometers" => Some(1000.0),
            "yard" | "yards" | "yd" | "yds" => Some(0.9144),
            "ft" | "foot" | "feet" => Some(0.3048),
            _ => None,
        },
        _ => None,
    }
}

/// A compass direction written at `i` with strict words ("north", "north east", "NE",
/// "south-western"): the direction and the words used.
fn direction_at(t: &[Tok], i: usize) -> Option<(Dir, usize)> {
    let strict = |k: usize| match t.get(k) {
        Some(Tok::W(w)) => compass(w).filter(|(_, s)| *s).map(|(d, _)| d),
        _ => None,
    };
    let d1 = strict(i)?;
    if let Some(d2) = strict(i + 1)
        && ((d1.ew == 0 && d2.ns == 0) || (d1.ns == 0 && d2.ew == 0))
    {
        return Some((Dir { ns: d1.ns + d2.ns, ew: d1.ew + d2.ew }, 2));
    }
    Some((d1, 1))
}

/// Direction bits: north, south, east, west.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Dir {
    pub(super) ns: i8,
    pub(super) ew: i8,
}

pub(super) fn compass(word: &str) -> Option<(Dir, bool)> {
    // (direction, strict): non-strict words ("top", "left") count only next to a region
    // noun or another direction.
    let d = |ns, ew| Some((Dir { ns, ew }, true));
    let soft = |ns, ew| Some((Dir { ns, ew }, false));
    match word {
        "north" | "northern" | "northside" => d(1, 0),
        "south" | "southern" | "southside" => d(-1, 0),
        "east" | "eastern" | "eastside" => d(0, 1),
        "west" | "western" | "westside" => d(0, -1),
        "northwest" | "northwestern" | "nw" => d(1, -1),
        "northeast" | "northeastern" | "ne" => d(1, 1),
        "southwest" | "southwestern" | "sw" => d(-1, -1),
        "southeast" | "southeastern" | "se" => d(-1, 1),
        "top" | "upper" => soft(1, 0),
        "bottom" | "lower" => soft(-1, 0),
        "left" => soft(0, -1),
        "right" => soft(0, 1),
        _ => None,
    }
}

/// Optimal-string-alignment Damerau–Levenshtein distance.
pub(super) fn damerau(a: &[char], b: &[char]) -> usize {
    let (n, m) = (a.len(), b.len());
    let w = m + 1;
    let mut d = vec![0usize; (n + 1) * w];
    for i in 0..=n {
        d[i * w] = i;
    }
    for (j, v) in d.iter_mut().enumerate().take(m + 1) {
        *v = j;
    }
    for i in 1..=n {
        for j in 1..=m {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut v = (d[(i - 1) * w + j] + 1).min(d[i * w + j - 1] + 1).min(d[(i - 1) * w + j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                v = v.min(d[(i - 2) * w + j - 2] + 1);
            }
            d[i * w + j] = v;
        }
    }
    d[n * w + m]
}

/// A word as it sounds, for misspellings by ear ("stashun", "sentral"): `tion`/`sion` → `shun`,
/// `ph` → `f`, `ck` → `k`, a soft `c` → `s`, a hard `c` and `q` → `k`, `z` → `s`; doubled letters
/// once.
pub(super) fn phonetic(w: &[char]) -> Vec<char> {
    let mut out = Vec::with_capacity(w.len());
    let mut i = 0;
    let starts = |i: usize, pat: &str| pat.chars().enumerate().all(|(k, p)| w.get(i + k) == Some(&p));
    while let Some(&c) = w.get(i) {
        if starts(i, "tion") || starts(i, "sion") {
            out.extend("shun".chars());
            i += 4;
            continue;
        }
        if starts(i, "ph") || starts(i, "ck") {
            out.push(if c == 'p' { 'f' } else { 'k' });
            i += 2;
            continue;
        }
        out.push(match c {
            'c' if matches!(w.get(i + 1), Some('e' | 'i' | 'y')) => 's',
            'c' | 'q' => 'k',
            'z' => 's',
            _ => c,
        });
        i += 1;
    }
    out.dedup();
    out
}

/// Misspellings allowed in a name of `len` letters.
pub(super) fn tolerance(len: usize) -> usize {
    match len {
        0..=4 => 0,
        5..=7 => 1,
        _ => 2,
    }
}

impl Embedded {
    /// The landmark or park named at `i`: `(location, tokens used)`.
    pub(super) fn landmark_at(&self, t: &[Tok], i: usize) -> Option<(Loc, usize)> {
        if !matches!(t.get(i), Some(Tok::W(_))) {
            return None;
        }
        // Exact matches first (aliases included), longest name first.
        for g in &self.places.gazetteer {
            if let Some(ws) = words_at(t, i, g.words.len())
                && ws.iter().zip(&g.words).all(|(a, b)| *a == b.as_str())
            {
                return Some((g.loc, g.words.len()));
            }
        }
        // Then misspellings of canonical names.
        let mut best: Option<(usize, usize, Loc)> = None; // (distance, tokens, loc)
        for g in self.places.gazetteer.iter().filter(|g| g.fuzzy) {
            let key: Vec<char> = g.key.chars().collect();
            let tol = tolerance(key.len());
            if tol == 0 {
                continue;
            }
            let k = g.words.len();
            for len in (1..=k + 1).rev() {
                let Some(ws) = words_at(t, i, len) else {
                    continue;
                };
                // A word the lexicons know is not a misspelt part of a name.
                if ws.iter().any(|w| !g.words.iter().any(|gw| gw == w) && self.lexicon.vocab.contains(*w)) {
                    continue;
                }
                let window: Vec<char> = ws.concat().chars().collect();
                if window.len() > MAX_FUZZY_CHARS {
                    continue;
                }
                // Letters as written, then as they sound ("stashun" is "station").
                let near = |a: &[char], b: &[char]| {
                    (a.len().abs_diff(b.len()) <= tol && a.first() == b.first()).then(|| damerau(a, b))
                };
                let sound: Vec<char> = phonetic(&window);
                let Some(d) = [near(&window, &key), near(&sound, &g.sound)].into_iter().flatten().min() else {
                    continue;
                };
                if d <= tol && best.is_none_or(|(bd, bl, _)| d < bd || (d == bd && len > bl)) {
                    best = Some((d, len, g.loc));
                }
            }
        }
        best.map(|(_, len, loc)| (loc, len))
    }

    /// A place given relative to a landmark or an intersection, at `i`: "north of City Hall"
    /// (moved [`RELATIVE_DEFAULT_M`] north; a diagonal moves that far along the diagonal),
    /// "200 m east of Central Station", "300 metres to the west of …", "between the Museum and
    /// City Hall" (the midpoint). The anchor keeps the place's kind and radius (a midpoint: the
    /// larger radius; an intersection's kind only when both are intersections). Relative places
    /// are anchored only on landmarks (Central Park included) and intersections.
    pub(super) fn relative_at(&self, t: &[Tok], i: usize) -> Option<(Loc, usize)> {
        let mut j = i;
        let mut dist = None;
        if let Some(Tok::N(d)) = t.get(j)
            && let Some(unit) = metres_per(t.get(j + 1))
        {
            dist = Some(d * unit);
            j += 2;
        }
        let skip_the = |k: usize| if is_w(t.get(k), &["the"]) { k + 1 } else { k };
        if dist.is_none() && is_w(t.get(j), &["between"]) {
            let k = skip_the(j + 1);
            let (a, la) = self.anchor_at(t, k)?;
            let k = k + la;
            if !(is_w(t.get(k), &["and"]) || is_p(t.get(k), &['&'])) {
                return None;
            }
            let k = skip_the(k + 1);
            let (b, lb) = self.anchor_at(t, k)?;
            let both = a.kind == LocKind::Intersection && b.kind == LocKind::Intersection;
            let kind = if both { LocKind::Intersection } else { LocKind::Landmark };
            let mid = Loc { x: (a.x + b.x) / 2.0, y: (a.y + b.y) / 2.0, r: a.r.max(b.r), kind };
            return Some((mid, k + lb - i));
        }
        while is_w(t.get(j), &["just", "directly", "due", "slightly", "further", "right"]) {
            j += 1;
        }
        if is_w(t.get(j), &["to"]) && is_w(t.get(j + 1), &["the"]) {
            j += 2;
        }
        let (dir, len) = direction_at(t, j)?;
        j += len;
        if !is_w(t.get(j), &["of"]) {
            return None;
        }
        j = skip_the(j + 1);
        let (a, la) = self.anchor_at(t, j)?;
        let d = dist.unwrap_or(RELATIVE_DEFAULT_M);
        let (ew, ns) = (f64::from(dir.ew), f64::from(dir.ns));
        let step = if dir.ew != 0 && dir.ns != 0 { d / 2f64.sqrt() } else { d };
        Some((Loc { x: a.x + ew * step, y: a.y + ns * step, ..a }, j + la - i))
    }

    /// A landmark or an intersection at `i` (what relative places anchor on).
    fn anchor_at(&self, t: &[Tok], i: usize) -> Option<(Loc, usize)> {
        self.landmark_at(t, i)
            .or_else(|| self.road_at(t, i))
            .filter(|(l, _)| matches!(l.kind, LocKind::Landmark | LocKind::Intersection))
    }

    /// A road mention at `i`: `(is avenue, road id, has a suffix, tokens used)`.
    pub(super) fn road_mention(&self, t: &[Tok], i: usize) -> Option<(bool, usize, bool, usize)> {
        let word = match t.get(i) {
            Some(Tok::W(w)) => w.clone(),
            Some(Tok::N(v)) if v.fract() == 0.0 && *v >= 1.0 && *v <= 99.0 => {
                // "5 avenue"? Only with a suffix.
                let n = *v as u32;
                let suffix = match (n % 10, n % 100) {
                    (_, 11..=13) => "th",
                    (1, _) => "st",
                    (2, _) => "nd",
                    (3, _) => "rd",
                    _ => "th",
                };
                if !self.is_avenue_word(t.get(i + 1)) {
                    return None;
                }
                format!("{n}{suffix}")
            }
            _ => return None,
        };
        if let Some(a) = self.places.avenues.iter().find(|a| a.core == word) {
            let suffix = self.is_avenue_word(t.get(i + 1));
            return Some((true, a.id, suffix, 1 + usize::from(suffix)));
        }
        let chars: Vec<char> = word.chars().collect();
        let street = self.places.streets.iter().find(|s| s.core == word).or_else(|| {
            if chars.len() < 5 || self.lexicon.vocab.contains(&word) {
                return None;
            }
            self.places.streets.iter().find(|s| {
                let c: Vec<char> = s.core.chars().collect();
                c.len() >= 5 && c.first() == chars.first() && damerau(&c, &chars) <= 1
            })
        })?;
        let suffix = self.is_street_word(t.get(i + 1));
        Some((false, street.id, suffix, 1 + usize::from(suffix)))
    }

    pub(super) fn is_avenue_word(&self, t: Option<&Tok>) -> bool {
        match t {
            Some(Tok::W(w)) => {
                matches!(w.as_str(), "avenue" | "avenues" | "ave" | "av" | "avn")
                    || (w.len() >= 5
                        && w.starts_with('a')
                        && damerau(&w.chars().collect::<Vec<_>>(), &['a', 'v', 'e', 'n', 'u', 'e']) <= 1)
            }
            _ => false,
        }
    }

    pub(super) fn is_street_word(&self, t: Option<&Tok>) -> bool {
        match t {
            Some(Tok::W(w)) => {
                matches!(w.as_str(), "street" | "streets" | "st" | "str" | "road" | "rd")
                    || (w.len() >= 5
                        && w.starts_with('s')
                        && damerau(&w.chars().collect::<Vec<_>>(), &['s', 't', 'r', 'e', 'e', 't']) <= 1)
            }
            _ => false,
        }
    }

    /// An intersection or a road at `i`.
    pub(super) fn road_at(&self, t: &[Tok], i: usize) -> Option<(Loc, usize)> {
        let (av1, id1, suf1, len1) = self.road_mention(t, i)?;
        let j = i + len1;
        let connector = is_p(t.get(j), &['&', '/', '@', '+', 'x'])
            || is_w(
                t.get(j),
                &["and", "at", "x", "with", "crossing", "crosses", "meets", "meet", "intersects", "by", "n"],
            );
        if connector
            && let Some((av2, id2, _, len2)) = self.road_mention(t, j + 1)
            && av1 != av2
        {
            let key = if av1 { (id1, id2) } else { (id2, id1) };
            if let Some(loc) = self.places.intersections.get(&key) {
                return Some((*loc, len1 + 1 + len2));
            }
        }
        if suf1 {
            return self.places.roads.get(&id1).map(|l| (*l, len1));
        }
        None
    }

    /// A compass region at `i` ("north-west quadrant", "the east side", "top left corner").
    pub(super) fn compass_at(&self, t: &[Tok], i: usize) -> Option<(Loc, usize)> {
        let Some(Tok::W(w1)) = t.get(i) else {
            return None;
        };
        let (d1, strict1) = compass(w1)?;
        let mut j = i + 1;
        let mut dir = d1;
        let mut paired = false;
        let mut k = j;
        if is_p(t.get(k), &['-', '/']) {
            k += 1;
        }
        if let Some(Tok::W(w2)) = t.get(k)
            && let Some((d2, _)) = compass(w2)
        {
            let pure_ns = |d: Dir| d.ns != 0 && d.ew == 0;
            let pure_ew = |d: Dir| d.ew != 0 && d.ns == 0;
            if (pure_ns(d1) && pure_ew(d2)) || (pure_ew(d1) && pure_ns(d2)) {
                dir = Dir { ns: d1.ns + d2.ns, ew: d1.ew + d2.ew };
                paired = true;
                j = k + 1;
            }
        }
        let noun = is_w(t.get(j), REGION_NOUNS);
        if noun {
            j += 1;
        }
        if !strict1 && !noun && !paired {
            return None;
        }
        // "heading east", "driving north": a direction of motion, not a region.
        let motion = i > 0
            && is_w(
                t.get(i - 1),
                &[
                    "heading",
                    "headed",
                    "going",
                    "moving",
                    "driving",
                    "travelling",
                    "traveling",
                    "walking",
                    "running",
                    "riding",
                    "towards",
                    "toward",
                    "due",
                    "fleeing",
                ],
            );
        if motion && !noun {
            return None;
        }
        // "north of city hall" is about city hall, not the north side.
        if is_w(t.get(j), &["of"]) {
            let mut k = j + 1;
            if is_w(t.get(k), &["the"]) {
                k += 1;
            }
            if is_w(t.get(k), &["city", "town", "map"]) && self.landmark_at(t, k).is_none() {
                j = k + 1;
            } else if !noun {
                return None;
            }
        }
        let s = self.size;
        let (x, y) = (s * (0.5 + 0.25 * f64::from(dir.ew)), s * (0.5 + 0.25 * f64::from(dir.ns)));
        Some((Loc { x, y, r: s / 4.0, kind: LocKind::Region }, j - i))
    }
}
