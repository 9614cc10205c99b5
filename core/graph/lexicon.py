"""Word lists the parser's rules rely on: movement verbs, particles, role cue words, inflection."""
from __future__ import annotations

# Verbs that describe a body movement. spaCy's small model often tags these as nouns in
# lowercase, unpunctuated captions ("a person walk forward"), so membership here lets the parser
# promote a mis-tagged word back to a verb.
MOVEMENT_VERBS: frozenset[str] = frozenset("""
walk run jog jump hop skip kick punch throw catch wave raise lift lower bow turn spin rotate squat
crouch kneel sit stand lean bend stretch step stumble dance clap swing push pull pick put place
reach grab climb crawl fall shake nod move go come stop march sprint stroll tiptoe limp shuffle
sidestep strafe skate slide roll flip cartwheel lunge stomp stamp tap twist wiggle wobble sway rock
bounce leap dive duck dodge block strike hit slap fight swim fly flap float lie rise
tilt gesture salute shrug stagger trip stride pace hike wander
wipe wash clean brush comb scratch rub pat touch hold carry drag lay drop toss
open close drink eat pour stir sweep mop paint draw write play pose perform
greet hug embrace yawn drive paddle ski skateboard pedal cycle
dribble shoot serve hurl swat juggle knock wrestle tackle spar hammer chop dig
stir shake shiver tremble crouch squat sneak creep wave raise kneel lunge lean slouch hunch
straighten extend fold uncross flex pump curl press lift stretch exercise
skip mimic imitate gallop prance strut swagger glide hover descend
ascend mount dismount enter exit return approach retreat advance follow chase
recover fidget twirl pivot spiral zigzag whirl stroke amble gesticulate strum cast drum box
beat stretch wiggle shimmy moonwalk waltz tango salsa boogie hula skip somersault handstand
saunter tread trudge plod trot race rush dash bolt veer curve stick hoist elevate lumber point beckon reply respond
""".split())

# Verbs that only frame another verb: "starts to walk", "keeps walking" -> the action is "walk".
ASPECTUAL_VERBS: frozenset[str] = frozenset(
    "start begin continue proceed keep resume try attempt go_on seem appear want like".split()
)

# Verbs that are never actions on their own (states, perception, speech, light framing).
NON_MOVEMENT_VERBS: frozenset[str] = frozenset("""
be have seem appear look see watch want need like love hate think know feel hear listen
say tell talk speak sing ask answer use let cause help try attempt mean become
remain stay wait rest happen sound imagine pretend plan decide seem wish hope count face
""".split())

# Light verbs whose object noun names the movement: "takes four steps", "performs a jump".
LIGHT_VERBS: frozenset[str] = frozenset("make take do perform execute give carry complete".split())
MOVEMENT_NOUNS: frozenset[str] = frozenset("""
step jump hop kick punch turn spin rotation squat bow wave lunge leap cartwheel somersault flip
roll circle motion movement gesture dance walk run jog stride sprint push pull throw swing
jumping_jack jack stretch crouch twist bend pirouette curtsy salute clap stomp shuffle
sidestep sidejump handstand somersault u-turn
""".split())

# Particles kept in the action's verb: "sit down", "turn around", "pick up".
PARTICLES: frozenset[str] = frozenset("up down around round over off out away back in on aside".split())
# (verb, particle) pairs that are phrasal even when spaCy attaches the particle as an adverb.
PHRASAL: frozenset[tuple[str, str]] = frozenset({
    ("sit", "down"), ("sit", "up"), ("stand", "up"), ("get", "up"), ("get", "down"), ("lie", "down"),
    ("turn", "around"), ("turn", "round"), ("turn", "back"), ("turn", "over"), ("pick", "up"),
    ("put", "down"), ("put", "away"), ("set", "down"), ("lay", "down"), ("bend", "down"),
    ("bend", "over"), ("crouch", "down"), ("kneel", "down"), ("squat", "down"), ("jump", "up"),
    ("look", "around"), ("look", "down"), ("look", "up"), ("look", "back"), ("step", "back"), ("step", "forward"), ("step", "aside"), ("fall", "down"),
    ("fall", "over"), ("climb", "up"), ("climb", "down"), ("lift", "up"), ("reach", "out"),
    ("walk", "away"), ("walk", "back"), ("get", "back"), ("turn", "on"), ("come", "back"), ("go", "back"), ("run", "away"),
    ("throw", "away"), ("spin", "around"), ("move", "back"), ("wave", "around"), ("stand", "still"),
    ("warm", "up"), ("cool", "down"), ("calm", "down"), ("kick", "off"), ("take", "off"),
    ("hold", "up"), ("hold", "out"), ("stretch", "out"), ("bow", "down"), ("sit", "back"),
    # raising an arm: "puts his hand up", "sticks an arm up", "shoots the right arm up"
    ("put", "up"), ("stick", "up"), ("shoot", "up"), ("throw", "up"), ("reach", "up"), ("stick", "out"),
})

# Direction words (adverbs or the noun after "to the"): ARGM-DIR.
DIRECTION_WORDS: frozenset[str] = frozenset("""
forward forwards backward backwards back up down left right around sideways sideway side
clockwise counterclockwise anticlockwise counter-clockwise straight ahead aside upward upwards
downward downwards away front behind outward outwards inward inwards across home diagonally
diagonal leftward leftwards rightward rightwards north south east west overhead
""".split())

# Repetition and time words: ARGM-TMP.
TIME_WORDS: frozenset[str] = frozenset("""
twice once thrice again then first firstly finally afterwards afterward later before after
repeatedly continuously constantly now soon briefly immediately still meanwhile simultaneously
eventually next lastly already quickly_then
""".split())
# Connectors that order actions; they are kept as ARGM-TMP nodes but left out of local descriptions.
CONNECTOR_WORDS: frozenset[str] = frozenset(
    "then afterwards afterward later finally next lastly first firstly eventually meanwhile simultaneously".split()
)
# Nouns that make "N times" / "for N seconds" temporal.
TIME_NOUNS: frozenset[str] = frozenset("time times second seconds minute minutes moment while".split())
# Nouns of distance or count: "four steps", "90 degrees" (SRL's ARGM-EXT, which maps to OTHERS).
EXTENT_NOUNS: frozenset[str] = frozenset("""
step steps meter meters metre metres degree degrees foot feet yard yards lap laps round rounds
centimeter centimeters centimetre centimetres cm m km inch inches mile miles pace paces
""".split())
# Nouns that make "in a ... way" / "at a ... speed" a manner.
MANNER_NOUNS: frozenset[str] = frozenset("way manner fashion style speed pace tempo motion rhythm mood hurry rush".split())
# Nouns that make "in a circle" / "on the spot" a location.
LOCATION_PREPS: frozenset[str] = frozenset("in on at inside within near beside above below under beneath behind over onto between".split())
PATH_PREPS: frozenset[str] = frozenset("along through across past via around up down from out".split())
GOAL_PREPS: frozenset[str] = frozenset("to towards toward into onto until till".split())
BODY_PARTS: frozenset[str] = frozenset("""
arm arms hand hands leg legs foot feet knee knees head hip hips shoulder shoulders elbow elbows wrist
wrists finger fingers toe toes body torso chest back waist neck ankle ankles fist fists palm palms
thigh thighs heel heels upper lower side
""".split())
# Words that name the agent; used to spot a verb mis-tagged right after its subject.
SUBJECT_WORDS: frozenset[str] = frozenset("""
person man woman human someone somebody he she they guy lady individual figure character boy girl
child people subject actor player dancer it being persons persone
boxer athlete
""".split())

# Irregular third-person forms and lemmas of inflected forms the rules see most.
IRREGULAR_3SG: dict[str, str] = {"be": "is", "have": "has", "do": "does", "go": "goes"}
IRREGULAR_LEMMA: dict[str, str] = {
    "ran": "run", "running": "run", "sat": "sit", "sitting": "sit", "stood": "stand", "fell": "fall",
    "threw": "throw", "thrown": "throw", "caught": "catch", "knelt": "kneel", "kneeled": "kneel",
    "lying": "lie", "went": "go", "gone": "go", "came": "come", "took": "take",
    "taken": "take", "made": "make", "did": "do", "done": "do", "swung": "swing", "spun": "spin",
    "stepping": "step", "stepped": "step", "hopping": "hop", "hopped": "hop", "skipping": "skip",
    "skipped": "skip", "jogging": "jog", "jogged": "jog", "clapping": "clap", "clapped": "clap",
    "stopping": "stop", "stopped": "stop", "swimming": "swim", "nodding": "nod", "nodded": "nod",
    "leapt": "leap", "rose": "rise", "risen": "rise", "got": "get", "getting": "get", "put": "put",
    "putting": "put", "hit": "hit", "hitting": "hit", "dug": "dig", "dove": "dive", "hung": "hang",
    "struck": "strike", "shook": "shake", "bent": "bend", "held": "hold", "led": "lead",
    "tapping": "tap", "tapped": "tap", "flapping": "flap", "grabbing": "grab", "grabbed": "grab",
    "dragging": "drag", "dragged": "drag", "patting": "pat", "patted": "pat", "wiping": "wipe",
    "trodden": "tread", "trod": "tread", "trotting": "trot", "trotted": "trot", "shot": "shoot",
    "shooting": "shoot", "stuck": "stick", "sticking": "stick", "plodding": "plod", "plodded": "plod",
}


# Misspellings seen in KIT-ML captions, and light verbs that head a movement ("making a turn").
ALIASES: dict[str, str] = {
    "perfom": "perform", "perfoms": "perform", "preforms": "perform", "wavs": "wave", "wolk": "walk",
    "walds": "walk", "wals": "walk", "walkes": "walk", "jumpes": "jump", "truns": "turn",
}
PROMOTABLE_LIGHT_VERBS: frozenset[str] = frozenset({"make", "perform", "take", "do"})


def movement_lemma(word: str) -> str | None:
    """Lemma of `word` when it is a (possibly inflected or misspelled) movement verb, else None."""
    w = word.lower()
    if w in ALIASES:
        return ALIASES[w]
    if w in IRREGULAR_LEMMA:
        lemma = IRREGULAR_LEMMA[w]
        return lemma if lemma in MOVEMENT_VERBS else None
    candidates = [w]
    if w.endswith("ies"):
        candidates.append(w[:-3] + "y")
    if w.endswith("es"):
        candidates.append(w[:-2])
    if w.endswith("s"):
        candidates.append(w[:-1])
    if w.endswith("ing"):
        candidates += [w[:-3], w[:-3] + "e"]
    if w.endswith("ed"):
        candidates += [w[:-2], w[:-1]]
    for c in candidates:
        if c in MOVEMENT_VERBS or c in PROMOTABLE_LIGHT_VERBS:
            return c
    return None


# Movement nouns too vague to name an action ("performs a movement" stays "perform").
GENERIC_MOVEMENT_NOUNS: frozenset[str] = frozenset("motion movement gesture circle".split())


def movement_noun_lemma(word: str) -> str | None:
    """'steps' -> 'step', 'sidesteps' -> 'sidestep' when the noun names a movement, else None."""
    w = word.lower()
    for c in (w, w[:-1] if w.endswith("s") else w, w[:-2] if w.endswith("es") else w):
        if c in GENERIC_MOVEMENT_NOUNS:
            return None
        if c in MOVEMENT_NOUNS or c in MOVEMENT_VERBS:
            return c
    return None


def verb_lemma_of_3sg(word: str) -> str:
    """'guides' -> 'guide', 'reaches' -> 'reach', 'carries' -> 'carry' (for verbs the tagger missed)."""
    w = word.lower()
    if w in IRREGULAR_LEMMA:
        return IRREGULAR_LEMMA[w]
    if w.endswith("ies") and len(w) > 4:
        return w[:-3] + "y"
    if w.endswith(("ches", "shes", "sses", "xes", "zes", "oes")):
        return w[:-2]
    return w[:-1] if w.endswith("s") and not w.endswith("ss") else w


def third_person(lemma: str) -> str:
    """'walk' -> 'walks', 'catch' -> 'catches', 'carry' -> 'carries', 'go' -> 'goes'."""
    if lemma in IRREGULAR_3SG:
        return IRREGULAR_3SG[lemma]
    if lemma.endswith(("s", "sh", "ch", "x", "z", "o")):
        return lemma + "es"
    if len(lemma) > 1 and lemma.endswith("y") and lemma[-2] not in "aeiou":
        return lemma[:-1] + "ies"
    return lemma + "s"
