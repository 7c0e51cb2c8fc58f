//! Symbols (places and lexicon phrases recognised in the tokens), clauses, and the grouping
//! of a clause's targets and places.

use citymap::scenario::{Target, TaskType};

use super::lexicon::Lex;
use super::places::{Loc, LocKind};
use super::tokenizer::Tok;
use super::{COORD_RADIUS, Embedded};

/// A recognised unit of the instruction.
#[derive(Clone, Debug, PartialEq)]
pub(super) enum Sym {
    Lex(Lex),
    Loc(Loc),
    Word(String),
    Num(f64),
    Punct(char),
}

/// One item of a clause, in order.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Item {
    /// A target, with the count written before it ("two pedestrians"), if any.
    Target(Target, Option<usize>),
    Loc(Loc),
    There,
    AreaWord,
}

/// A clause after analysis.
#[derive(Clone, Debug, Default)]
pub(super) struct Clause {
    pub(super) verb: Option<TaskType>,
    /// The verb is generic ("keep an eye on", "watch", "look at"): each task takes its type
    /// from its target (`verb` then only marks the clause as having a verb).
    pub(super) generic: bool,
    pub(super) negated: bool,
    pub(super) question: bool,
    pub(super) items: Vec<Item>,
    pub(super) prio: Option<f64>,
    pub(super) suspect: bool,
    /// The clause follows a split word ("then", "finally"), not only punctuation.
    pub(super) after_split: bool,
    /// The clause opens with a target or a place (", the museum and the stadium").
    pub(super) list_like: bool,
    /// "another", "a second", "one more": a task identical to an earlier one is wanted
    /// again (two vehicles to track in one area), not a repetition to drop.
    pub(super) another: bool,
}

/// Attach verbless clauses to a neighbouring verb clause; drop negated ones and questions.
/// A verbless clause goes to the verb clause before it, unless it opens the instruction or
/// follows a split word ("then, when possible, inspect …"), when it goes to the one after.
/// It brings its targets, its places (only to a clause that has none) and its priority.
/// Returns the verb clauses and the priority of the instruction's opening ("Urgent: …").
pub(super) fn merge(clauses: Vec<Clause>) -> (Vec<Clause>, Option<f64>) {
    fn absorb(into: &mut Clause, from: Clause, front: bool) {
        let has_loc = into.items.iter().any(|i| matches!(i, Item::Loc(_)));
        let has_target = from.items.iter().any(|i| matches!(i, Item::Target(..)));
        let list = from.list_like;
        let items: Vec<Item> =
            from.items.into_iter().filter(|i| has_target || !has_loc || list || !matches!(i, Item::Loc(_))).collect();
        if front {
            let mut v = items;
            v.append(&mut into.items);
            into.items = v;
        } else {
            into.items.extend(items);
        }
        into.prio = highest(into.prio, from.prio);
        into.suspect |= from.suspect;
    }
    let mut out: Vec<Clause> = Vec::new();
    let mut pending: Vec<Clause> = Vec::new();
    let mut global: Option<f64> = None;
    let mut prev_live = false; // the clause before was a kept verb clause (or attached to one)
    for c in clauses {
        if c.negated || c.question {
            prev_live = false;
            continue;
        }
        if c.verb.is_some() {
            let mut c = c;
            for p in pending.drain(..).rev() {
                if out.is_empty() {
                    global = highest(global, p.prio);
                }
                absorb(&mut c, p, true);
            }
            out.push(c);
            prev_live = true;
            continue;
        }
        if prev_live && !c.after_split {
            if let Some(prev) = out.last_mut() {
                absorb(prev, c, false);
            }
        } else {
            pending.push(c);
        }
    }
    if let Some(prev) = out.last_mut() {
        for p in pending {
            absorb(prev, p, false);
        }
    }
    (out, global)
}

/// Number words that count targets ("two pedestrians").
const COUNT_WORDS: [&str; 20] = [
    "one",
    "two",
    "three",
    "four",
    "five",
    "six",
    "seven",
    "eight",
    "nine",
    "ten",
    "eleven",
    "twelve",
    "thirteen",
    "fourteen",
    "fifteen",
    "sixteen",
    "seventeen",
    "eighteen",
    "nineteen",
    "twenty",
];

/// The count written before the target at `k` ("track two pedestrians", "the 4 traffic lights",
/// "three red trucks"): a number or a number word, at most two other words before the target.
pub(super) fn count_before(syms: &[Sym], k: usize) -> Option<usize> {
    let mut j = k;
    for _ in 0..3 {
        j = j.checked_sub(1)?;
        match syms.get(j)? {
            Sym::Num(v) if v.fract() == 0.0 && *v >= 1.0 => {
                return Some(if *v >= usize::MAX as f64 { usize::MAX } else { *v as usize });
            }
            Sym::Word(w) => {
                if let Some(n) = COUNT_WORDS.iter().position(|c| c == w) {
                    return Some(n + 1);
                }
                // "a couple of cars", "a pair of joggers"
                if w == "of"
                    && matches!(j.checked_sub(1).and_then(|p| syms.get(p)), Some(Sym::Word(c)) if c == "couple" || c == "pair")
                {
                    return Some(2);
                }
                if matches!(w.as_str(), "and" | "or" | "of" | "at" | "near" | "on" | "in" | "by") {
                    return None;
                }
            }
            _ => return None,
        }
    }
    None
}

/// The higher of two priority levels (when several appear, the highest wins).
pub(super) fn highest(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

/// A target class with how many of it a group asks for (`None`: not counted, one task).
pub(super) type Counted = (Target, Option<usize>);

/// Group a clause's items: targets gather until a place follows; places attach to the
/// current targets; a target after a place starts a new group. Places before any target go
/// to the first group; a group with no place takes the places of the group before it.
/// Targets of one class in one group are one target; their counts add up ("two cars and
/// three trucks" is five vehicles; an uncounted mention next to a counted one counts one).
pub(super) fn groups(items: &[Item]) -> Vec<(Vec<Counted>, Vec<Loc>, bool)> {
    let mut out: Vec<(Vec<Counted>, Vec<Loc>, bool)> = Vec::new();
    let mut targets: Vec<Counted> = Vec::new();
    let mut locs: Vec<Loc> = Vec::new();
    let mut area = false;
    let mut leading: Vec<Loc> = Vec::new();
    for it in items {
        match it {
            Item::Target(t, n) => {
                if !locs.is_empty() {
                    out.push((std::mem::take(&mut targets), std::mem::take(&mut locs), area));
                    area = false;
                }
                match targets.iter_mut().find(|(c, _)| c == t) {
                    Some((_, m)) => {
                        *m = match (*m, *n) {
                            (None, None) => None,
                            (a, b) => Some(a.unwrap_or(1).saturating_add(b.unwrap_or(1))),
                        }
                    }
                    None => targets.push((*t, *n)),
                }
            }
            Item::Loc(l) => {
                if targets.is_empty() && out.is_empty() && !area {
                    leading.push(*l);
                } else if !locs.contains(l) {
                    locs.push(*l);
                }
            }
            Item::AreaWord => area = true,
            Item::There => {}
        }
    }
    if !targets.is_empty() || !locs.is_empty() || out.is_empty() {
        out.push((targets, locs, area));
    }
    // Leading places (before any target) belong to the first group.
    if !leading.is_empty()
        && let Some(first) = out.first_mut()
    {
        let mut l = leading;
        for x in first.1.drain(..) {
            if !l.contains(&x) {
                l.push(x);
            }
        }
        first.1 = l;
    }
    // A group without a place shares the place of its neighbour.
    for k in 0..out.len() {
        if out[k].1.is_empty() {
            let other = if k > 0 { out.get(k - 1) } else { out.get(k + 1) };
            if let Some(o) = other {
                let l = o.1.clone();
                out[k].1 = l;
            }
        }
    }
    out
}

impl Embedded {
    /// The symbols of the tokens, each with the index of its first token.
    pub(super) fn symbols(&self, t: &[Tok]) -> (Vec<Sym>, Vec<usize>) {
        let mut out = Vec::with_capacity(t.len());
        let mut starts = Vec::with_capacity(t.len());
        let mut i = 0;
        while i < t.len() {
            starts.push(i);
            if let Some(Tok::C(x, y)) = t.get(i) {
                out.push(Sym::Loc(Loc { x: *x, y: *y, r: COORD_RADIUS, kind: LocKind::Coord }));
                i += 1;
                continue;
            }
            if let Some((loc, len)) = self
                .relative_at(t, i)
                .or_else(|| self.landmark_at(t, i))
                .or_else(|| self.road_at(t, i))
                .or_else(|| self.compass_at(t, i))
            {
                out.push(Sym::Loc(loc));
                i += len.max(1);
                continue;
            }
            if let Some((lex, len)) = self.lexicon_at(t, i) {
                let s = self.size;
                out.push(match lex {
                    Lex::Region(x, y, r) => Sym::Loc(Loc { x: x * s, y: y * s, r: r * s, kind: LocKind::Region }),
                    other => Sym::Lex(other),
                });
                i += len.max(1);
                continue;
            }
            out.push(match t.get(i) {
                Some(Tok::W(w)) => Sym::Word(w.clone()),
                Some(Tok::N(v)) => Sym::Num(*v),
                Some(Tok::P(c)) => Sym::Punct(*c),
                Some(Tok::C(..)) | None => Sym::Punct(' '),
            });
            i += 1;
        }
        (out, starts)
    }

    /// Split the symbols into clauses and analyse each.
    pub(super) fn clauses(&self, syms: &[Sym]) -> Vec<Clause> {
        let mut out: Vec<Clause> = Vec::new();
        let mut cur: Vec<Sym> = Vec::new();
        let mut cur_neg = false;
        let mut cur_after_split = false;
        for (i, s) in syms.iter().enumerate() {
            // (the next clause is negated, this break is a split word, the clause ends in '?')
            let brk = match s {
                Sym::Punct(c) if matches!(c, ',' | ';' | '.' | '!' | '?' | ':' | '\n') => {
                    Some((false, false, *c == '?'))
                }
                Sym::Lex(Lex::Split) => Some((false, true, false)),
                Sym::Lex(Lex::SplitNeg) => Some((true, true, false)),
                Sym::Word(w) if w == "and" || w == "or" => {
                    let next = syms.get(i + 1..).unwrap_or_default().iter().find(|s| {
                        !matches!(s, Sym::Lex(Lex::Filler | Lex::Prio(_) | Lex::Split))
                            && !matches!(s, Sym::Word(w) if w == "to" || w == "go" || w == "just")
                    });
                    let verb_so_far = cur.iter().any(|s| matches!(s, Sym::Lex(Lex::Verb(_) | Lex::Generic)));
                    let items_so_far = cur.iter().any(|s| {
                        matches!(s, Sym::Loc(_) | Sym::Lex(Lex::Target(_) | Lex::Suspect | Lex::AreaWord | Lex::There))
                    });
                    match next {
                        Some(Sym::Lex(Lex::Verb(_) | Lex::Generic)) if !verb_so_far || items_so_far => {
                            Some((false, true, false))
                        }
                        Some(Sym::Lex(Lex::Neg)) => Some((false, true, false)),
                        _ => None,
                    }
                }
                _ => None,
            };
            let Some((neg_after, split_word, question)) = brk else {
                cur.push(s.clone());
                continue;
            };
            let content =
                cur.iter().any(|s| matches!(s, Sym::Lex(_) | Sym::Loc(_)) && !matches!(s, Sym::Lex(Lex::Filler)));
            if !cur.is_empty() {
                let mut c = self.analyse(&cur, cur_neg, question);
                c.after_split = cur_after_split;
                out.push(c);
            }
            cur.clear();
            cur_after_split = split_word || (!content && cur_after_split);
            cur_neg = neg_after || (!content && cur_neg);
        }
        if !cur.is_empty() {
            let mut c = self.analyse(&cur, cur_neg, false);
            c.after_split = cur_after_split;
            out.push(c);
        }
        out
    }

    pub(super) fn analyse(&self, syms: &[Sym], neg_start: bool, question_mark: bool) -> Clause {
        let mut c = Clause { negated: neg_start, ..Clause::default() };
        let first_word = syms.iter().find(|s| !matches!(s, Sym::Lex(Lex::Filler)));
        let wh = matches!(first_word, Some(Sym::Word(w)) if matches!(w.as_str(),
            "what" | "where" | "why" | "who" | "how" | "which" | "whose" | "what's" | "where's"
            | "who's" | "how's" | "whats" | "wheres"));
        let aux = matches!(first_word, Some(Sym::Word(w)) if matches!(w.as_str(),
            "is" | "are" | "was" | "were" | "does" | "did" | "has" | "have" | "do" | "am"));
        c.question = wh || (aux && question_mark);
        c.another = syms.windows(2).any(|w| {
            matches!(&w[0], Sym::Word(a) if a == "another")
                || matches!((&w[0], &w[1]), (Sym::Word(a), Sym::Word(b)) if (a == "a" && b == "second") || (a == "one" && b == "more"))
        }) || matches!(syms.last(), Some(Sym::Word(a)) if a == "another");
        c.list_like = matches!(
            syms.iter().find(|s| {
                !matches!(s, Sym::Lex(Lex::Filler)) && !matches!(s, Sym::Word(w) if w == "and" || w == "or")
            }),
            Some(Sym::Loc(_) | Sym::Lex(Lex::Target(_)))
        );
        let (mut weak, mut generic) = (false, false);
        for (pos, s) in syms.iter().enumerate() {
            match s {
                Sym::Lex(Lex::Verb(k)) if c.verb.is_none() => c.verb = Some(*k),
                Sym::Lex(Lex::Neg) if c.verb.is_none() => c.negated = true,
                Sym::Lex(Lex::WeakVerb) => weak = true,
                Sym::Lex(Lex::Generic) => generic = true,
                Sym::Lex(Lex::Target(t)) => c.items.push(Item::Target(*t, count_before(syms, pos))),
                Sym::Lex(Lex::Suspect) => c.suspect = true,
                Sym::Lex(Lex::Prio(w)) => c.prio = highest(c.prio, Some(*w)),
                Sym::Lex(Lex::There) => c.items.push(Item::There),
                Sym::Lex(Lex::AreaWord) => c.items.push(Item::AreaWord),
                Sym::Loc(l) => c.items.push(Item::Loc(*l)),
                _ => {}
            }
        }
        let named = c.items.iter().any(|i| matches!(i, Item::Target(..) | Item::Loc(_)));
        if c.verb.is_none() && (weak || generic) && named && !c.negated {
            c.verb = Some(TaskType::Inspection);
            c.generic = generic;
        }
        c
    }
}
