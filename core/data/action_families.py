"""Which CMU action families a description names: jump, squat, kick, sit down, ... (keyword rules).

An item of a built CMU folder (`python -m core.data build-cmu`) belongs to a family when at least
half of its descriptions name the action. The probes (`core.eval.probe_checks`) calibrate their
geometric checks on these items; a VAE stage can draw them more often (`boost_actions`).
"""
from __future__ import annotations

import re
from pathlib import Path

CMU_FAMILIES = ["jump", "squat", "kick", "sit down", "walk backwards", "side-step", "spin around",
                "pick up", "throw", "punch", "lie down", "get up", "hop on one leg"]

# family -> (a description names the action, ... unless it says this); case-insensitive, on one
# description. Exclusions veto descriptions with phrases that share the word but not the motion ("jumping jacks"
# are a jump but not the probe's, "a sit-up" is no sit, "thrown by someone" is a catch).
_V = r"(?:walk|walks|walking|walked|step|steps|stepping|stepped|move|moves|moving|moved|jog|jogs|jogging|go|goes|going|travels|shuffles|shuffling|runs|running|backs|backing)"
CMU_LABEL_RULES: dict[str, tuple[str, str]] = {
    "jump": (r"\b(jump|jumps|jumped|jumping|leap|leaps|leaped|leapt|leaping)\b",
             r"jumping[- ]?jacks?|jump(ing)?[- ]rope|\bjump(s|ing)? (on|with) (one|a single|his|her|their|the) (left |right )?(leg|foot)"),
    "squat": (r"\bsquat(s|ted|ting)?\b", r"squat[- ]?(jump|thrust)s?"),
    "kick": (r"\bkick(s|ed|ing)?\b", r"kick ?box\w*"),
    "sit down": (r"\b(sit|sits|sat)\b|\bsitting down\b|\btakes? a seat\b",
                 r"sit[- ]?ups?|\bsits? up\b|sat up|stool|ladder|ledge|platform|high|table|bar\b|roof|step\b|elevated|atop"),
    "walk backwards": (rf"\b{_V}\b[^.,;]{{0,25}}\bback(wards?|ward)\b|\bback(wards?|ward) ({_V})\b|\bbackpedal\w*", r""),
    "side-step": (r"\bside[- ]?(step|steps|stepping|stepped)\b|\b(walk|walks|walking|step|steps|stepping|move|moves|moving|shuffles|shuffling|runs|running|jogs|jogging)\b[^.,;]{0,15}\bsideways\b|\bstrafe\w*|\bgrapevine", r""),
    "spin around": (r"\b(spin|spins|spinning|spun|twirl|twirls|twirling|twirled|pirouettes?)\b|full circle|\b360\b|all the way around",
                    r"(spin|spins|spinning|twirl\w*) (his|her|their|both|the)? ?(arms?|hands?|wrists?|head|hips)|(arms?|hands?) (spin|twirl)\w*"),
    "pick up": (r"\bpick(s|ed|ing)?\b[^.,;]{0,30}\bup\b", r"\bpick(s|ed|ing)? up (speed|the pace|pace)|phone|glass|cup|hat\b|table|shelf"),
    "throw": (r"\b(throw|throws|throwing|threw|toss|tosses|tossing|tossed|pitch|pitches|pitching|pitched|hurl|hurls|hurling|hurled)\b",
              r"\bthrown\b|throw\w* (a |some |several )?(punch|punches|jabs)|throw\w* (his|her|their|both|the)? ?(arms?|hands?|head|body|self|himself|herself|fit)"),
    "punch": (r"\b(punch|punches|punching|punched|jab|jabs|jabbing|jabbed|boxing|boxes|boxer|uppercuts?)\b", r""),
    "lie down": (r"\b(lie|lies|lying|lay|lays|laying|laid)\b",
                 r"\b(lay|lays|laying|laid) (it|them|the|an?|something|down (the|an?|something))\b|\blying object"),
    "get up": (r"\b(get|gets|getting|got|stand|stands|standing|stood|rise|rises|rising|rose|push|pushes|pushing|pushed|picks? (himself|herself|themselves))\b (himself |herself |themselves |themself |back )?up\b|\bto (his|her|their) feet\b", r""),
    "hop on one leg": (r"\bhop\w*\b[^.,;]{0,30}\b(one|single|left|right)\b[^.,;]{0,6}\b(leg|foot)\b|\bone[- ](leg|foot)\w* hop\w*|\bhop\w* on (his|her|their|the) (left|right)",
                       r""),
}
# a get-up description must also say where from: the floor, lying, sitting on it, kneeling, ...;
# a pick-up one that it is from low down (not a phone off a table)
_ALSO = {
    "get up": re.compile(r"\b(floor|ground|lying|laying|lies|lay|prone|supine|knees|kneel\w*|crawl\w*|push-?ups?|on (his|her|their) back)\b"),
    "pick up": re.compile(r"\b(floor|ground|bends?|bending|bent|down|squats?|squatting|crouch\w*|kneel\w*|low)\b"),
}
MIN_LABEL_SHARE = 0.5     # at least half the descriptions of an item name the action


def names_action(family: str, text: str) -> bool:
    """Does this description name the family's action?"""
    inc, exc = CMU_LABEL_RULES[family]
    t = text.lower()
    if not re.search(inc, t) or (exc and re.search(exc, t)):
        return False
    return family not in _ALSO or bool(_ALSO[family].search(t))


def descriptions(root, name: str) -> list[str]:
    """The human descriptions of a built item (texts/<name>.txt, `caption#tokens#0.0#0.0` lines)."""
    path = Path(root) / "texts" / f"{name}.txt"
    return [ln.split("#", 1)[0] for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip()]


def cmu_families_of(texts: list[str]) -> tuple[list[str], list[str]]:
    """(families at least half the descriptions name, families any description names)."""
    if not texts:
        return [], []
    share = {f: sum(names_action(f, t) for t in texts) / len(texts) for f in CMU_FAMILIES}
    return [f for f, v in share.items() if v >= MIN_LABEL_SHARE], [f for f, v in share.items() if v > 0]


def item_families(root, names) -> list[list[str]]:
    """Per built item (an "@window" suffix read as its clip), the families at least half of its
    descriptions name: what a stage's `boost_actions` draws more often."""
    return [cmu_families_of(descriptions(root, n.split("@", 1)[0]))[0] for n in names]
