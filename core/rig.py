"""Humanoid rig roles (pelvis, spine, chest, neck, head, arms, legs) from bone names and topology.

Names decide where they follow a known convention (Bandai/CMU BVH, Character Creator, Mixamo,
Rigify, UE mannequin; the word patterns also read Biped- and DAZ-style names) or a rig map
(`presets/rigs/*.toml`, or a user's). Topology fills the gaps: the legs and the arms are the two
pairs of mirror-image chains (the arms are the pair whose junction also carries the head), the
chest is where the arms and the head part, the pelvis where the legs and the chest part.
Twist, share, finger, toe-digit and face bones are never chosen: names that carry such words
match no role, and topology follows the longest path of a chain. Geometry tells left from right
when names do not, and checks the names when the pose stands.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .motion import Skeleton
from .presets import PRESETS_DIR, Field, PresetError, load_preset

SIDED_ROLES = ("clavicle", "upper_arm", "forearm", "hand", "thigh", "shin", "foot", "toe")
CENTRE_ROLES = ("pelvis", "chest", "neck", "head")
SIDES = ("left", "right")
ROLE_KEYS = CENTRE_ROLES + tuple(f"{side}_{role}" for side in SIDES for role in SIDED_ROLES)
RIGS_DIR = PRESETS_DIR / "rigs"
RIG_MAP_SCHEMA = {
    "description": Field(str, required=False, default=""),
    "bones": {key: Field(str, required=False) for key in ROLE_KEYS},
}

_LIMBS = {"legs": ("thigh", "shin", "foot"), "arms": ("upper_arm", "forearm", "hand")}  # always there
_LIMB_ROLES = {"legs": ("thigh", "shin", "foot", "toe"), "arms": ("clavicle", "upper_arm", "forearm", "hand")}
_FIX = "add a rig map in presets/rigs (or pass rig_map)"
# (upper, lower) roles of one side: the lower must hang below the upper in the hierarchy, and its
# joint ends the upper bone
CHAIN_LINKS = (
    ("thigh", "shin"),
    ("shin", "foot"),
    ("foot", "toe"),
    ("clavicle", "upper_arm"),
    ("upper_arm", "forearm"),
    ("forearm", "hand"),
)
_COS45 = float(np.cos(np.radians(45.0)))


class RigError(ValueError):
    """A rig whose roles cannot be found or do not fit; the message names the role and the fix."""


@dataclass
class RigMap:
    """Bone indices of the humanoid roles in a `Skeleton`.

    `pelvis` is the lowest common ancestor of the thighs and the chest (the hips bone; a root or
    master bone above it carries no role); `chest` is where the arms and the neck part.
    """

    pelvis: int
    spine: list[int]  # bones from pelvis (excl.) up to chest (excl.), bottom to top; may be empty
    chest: int
    neck: int | None  # first bone between chest and head; None when the head sits on the chest
    head: int
    left: dict[str, int]  # role in SIDED_ROLES -> bone; "clavicle" and "toe" may be absent
    right: dict[str, int]
    up: np.ndarray | None = None  # unit up, armature space, when the pose used stands upright
    forward: np.ndarray | None = None  # unit facing direction (where the toes point), same condition
    notes: list[str] = field(default_factory=list)  # what was inferred or disagreed, one line each

    def bones(self) -> dict[str, int]:
        """Flat role -> bone: "pelvis", "spine_1".."spine_n" (bottom up), "chest", "neck", "head",
        "left_thigh", ...; absent roles are left out."""
        out = {"pelvis": self.pelvis}
        out.update({f"spine_{i + 1}": b for i, b in enumerate(self.spine)})
        out["chest"] = self.chest
        if self.neck is not None:
            out["neck"] = self.neck
        out["head"] = self.head
        for side, roles in zip(SIDES, (self.left, self.right), strict=True):
            out.update({f"{side}_{role}": roles[role] for role in SIDED_ROLES if role in roles})
        return out

    def as_rig_map(self, skeleton: Skeleton) -> dict[str, str]:
        """Role -> bone name for every role key found, in the form `load_rig_map` returns."""
        return {key: skeleton.names[b] for key, b in self.bones().items() if key in ROLE_KEYS}


def detect_rig(
    skeleton: Skeleton,
    rig_map: dict[str, str] | None = None,
    up: np.ndarray | None = None,
    pose: np.ndarray | None = None,
) -> RigMap:
    """Find the humanoid roles of `skeleton`; raises `RigError` naming the first one missing.

    `rig_map` (role -> bone name, any subset of `ROLE_KEYS`) overrides a matching preset, which
    overrides name patterns; topology completes the rest. `up` is the world up direction in
    armature space (default: guessed from the legs and the head). Geometry is read from `pose`,
    (B, 4, 4) armature-space bone matrices such as `motion.pose_matrices()[0]`, or else from the
    rest pose; BVH rest poses often do not stand (Bandai, CMU), so pass a standing frame when the
    names do not tell left from right.
    """
    body = _Body.of(skeleton, pose)
    notes: list[str] = []
    named = _named_roles(skeleton, rig_map, notes)
    up_dir = None if up is None else _unit(np.asarray(up, dtype=np.float64))
    if up is not None and up_dir is None:
        raise RigError("the up direction is a zero vector; pass a unit vector in armature space")
    roots, pair_problem = _limb_pairs(body, named, up_dir)
    limbs = {limb: _limb_pair(body, named, limb, roots.get(limb), pair_problem) for limb in _LIMBS}
    pelvis, chest, head = _centre(body, named, limbs)
    stance = _stance(body, limbs["legs"].chains, head, pelvis, chest, up_dir)
    if isinstance(stance, str):
        notes.append(f"geometry not used: {stance}")
    left, right = _sided_roles(body, named, limbs, pelvis, chest, stance, notes)
    neck_path = _between(body.parents, chest, head)
    # a named neck off the path is a pattern's guess, dropped, unless the user's map insists
    keep_neck = "neck" in named and (named["neck"] in neck_path or "neck" in (rig_map or {}))
    rig = RigMap(
        pelvis=pelvis,
        spine=_between(body.parents, pelvis, chest),
        chest=chest,
        neck=named["neck"] if keep_neck else next(iter(neck_path), None),
        head=head,
        left=left,
        right=right,
        up=None if isinstance(stance, str) else stance[0],
        forward=None if isinstance(stance, str) else stance[1],
        notes=notes,
    )
    _validate(body, rig)
    return rig


def load_rig_map(name_or_path: str) -> dict[str, str]:
    """Role -> bone name from `presets/rigs/<name>.toml` or a TOML file path (a `[bones]` table)."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = RIGS_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            known = ", ".join(rig_preset_names())
            raise PresetError(f"no rig preset '{name_or_path}' in {RIGS_DIR} (available: {known})")
    bones = load_preset(path, RIG_MAP_SCHEMA, "rigs")["bones"]
    return {key: name for key, name in bones.items() if name is not None}


def rig_preset_names() -> list[str]:
    """Names of the rig presets shipped in `presets/rigs`."""
    return sorted(p.stem for p in RIGS_DIR.glob("*.toml"))


def find_rig_preset(skeleton: Skeleton) -> str | None:
    """The preset whose bone names all exist in `skeleton` (the largest such map), or None."""
    present = set(skeleton.names)
    found = [
        (len(m), name)
        for name in rig_preset_names()
        if (m := load_rig_map(name)) and set(m.values()) <= present
    ]
    return max(found)[1] if found else None


# --- names ---------------------------------------------------------------------------------------

_TOKEN = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")
_SIDE_WORDS = {"l": "left", "left": "left", "r": "right", "right": "right"}
# Prefixes and infixes of known conventions that carry no role: "CC_Base_", "DEF-", "ORG-",
# "Bip01", the "Base" of "ToeBase", DAZ's "Bend", Advanced Skeleton's "_M".
_NEUTRAL_WORDS = {"cc", "base", "def", "org", "bip", "bone", "joint", "jnt", "bend", "m"}
# The whole remaining name must be one of these, so "ThighTwist01", "ToeBaseShareBone",
# "LeftHandIndex1", "BigToe1", "ik_foot_l" or "HeadTop_End" match no role.
_ROLE_WORDS = {
    "head": "head",
    "neck": "neck",
    "thigh": "thigh",
    "upleg": "thigh",
    "upperleg": "thigh",
    "shin": "shin",
    "calf": "shin",
    "leg": "shin",
    "lowerleg": "shin",
    "foot": "foot",
    "ankle": "foot",
    "toe": "toe",
    "toes": "toe",
    "ball": "toe",
    "clavicle": "clavicle",
    "collar": "clavicle",
    "shoulder": "clavicle",
    "upperarm": "upper_arm",
    "arm": "upper_arm",
    "uparm": "upper_arm",
    "shldr": "upper_arm",
    "forearm": "forearm",
    "lowerarm": "forearm",
    "hand": "hand",
    "wrist": "hand",
}
_END_WORDS = {"end", "nub", "tip", "top"}


def _words(name: str) -> list[str]:
    return [t.lower() for t in _TOKEN.findall(name.rsplit(":", 1)[-1])]


def _role_of_name(name: str) -> tuple[str, tuple[bool, bool]] | None:
    """(role key, rank) of a bone name, or None; a lower rank wins ("DEF-thigh.L" over
    "DEF-thigh.L.001" and over "ORG-thigh.L")."""
    words = _words(name)
    sides = {_SIDE_WORDS[w] for w in words if w in _SIDE_WORDS}
    core = "".join(w for w in words if w not in _SIDE_WORDS and w not in _NEUTRAL_WORDS and not w.isdigit())
    role = _ROLE_WORDS.get(core)
    rank = (any(w.isdigit() for w in words), "org" in words)
    if role in CENTRE_ROLES and not sides:
        return role, rank
    if role is not None and role not in CENTRE_ROLES and len(sides) == 1:
        return f"{sides.pop()}_{role}", rank
    return None


def _pattern_roles(names: list[str]) -> dict[str, int]:
    best: dict[str, tuple[tuple[bool, bool], int]] = {}
    for b, name in enumerate(names):
        found = _role_of_name(name)
        if found is not None and (found[0] not in best or (found[1], b) < best[found[0]]):
            best[found[0]] = (found[1], b)
    return {key: b for key, (_, b) in best.items()}


def _named_roles(skeleton: Skeleton, rig_map: dict[str, str] | None, notes: list[str]) -> dict[str, int]:
    """Role -> bone from name patterns, overridden by a matching preset, overridden by `rig_map`."""
    roles = _pattern_roles(skeleton.names)
    preset = find_rig_preset(skeleton)
    if preset is not None:
        roles.update({k: skeleton.index(n) for k, n in load_rig_map(preset).items()})
        notes.append(f"bone names from rig preset '{preset}'")
    for key, name in (rig_map or {}).items():
        if key not in ROLE_KEYS:
            raise RigError(f"rig map: unknown role '{key}' (roles: {', '.join(ROLE_KEYS)})")
        if name not in skeleton.names:
            raise RigError(f"rig map: {key} = '{name}' is not a bone of this armature; fix the rig map")
        roles[key] = skeleton.index(name)
    return roles


# --- topology and geometry -------------------------------------------------------------------------


@dataclass
class _Body:
    """The bone tree with its joint positions (armature space) and chain lengths."""

    names: list[str]
    parents: np.ndarray
    children: list[list[int]]
    heads: np.ndarray
    tails: np.ndarray
    seg: np.ndarray  # distance from the parent's head to this bone's head (0 at a root)
    reach: np.ndarray  # longest path from this bone's head down its subtree, to a leaf's tail
    main: np.ndarray  # the child on that longest path, -1 at a leaf
    tiny: float  # a distance that counts as zero

    @classmethod
    def of(cls, skeleton: Skeleton, pose: np.ndarray | None) -> _Body:
        frames = skeleton.rest if pose is None else np.asarray(pose, dtype=np.float64)
        if frames.shape != skeleton.rest.shape:
            raise RigError(
                f"pose must hold one 4x4 matrix per bone {skeleton.rest.shape}, got {frames.shape}"
            )
        heads = frames[:, :3, 3]
        tails = heads + frames[:, :3, 1] * skeleton.lengths[:, None]
        parents = skeleton.parents
        n = len(parents)
        children: list[list[int]] = [[] for _ in range(n)]
        seg = np.zeros(n)
        for b, p in enumerate(parents):
            if p >= 0:
                children[p].append(b)
                seg[b] = np.linalg.norm(heads[b] - heads[p])
        reach = np.linalg.norm(tails - heads, axis=1)
        main = np.full(n, -1)
        for b in range(n - 1, -1, -1):
            if children[b]:
                main[b] = max(children[b], key=lambda c: seg[c] + reach[c])
                reach[b] = seg[main[b]] + reach[main[b]]
        tiny = 1e-3 * max(float(reach.max(initial=0.0)), 1e-9)
        return cls(skeleton.names, parents, children, heads, tails, seg, reach, main, tiny)

    def chain(self, b: int) -> list[int]:
        """`b` and its descendants along the longest path."""
        out = [b]
        while self.main[out[-1]] >= 0:
            out.append(int(self.main[out[-1]]))
        return out

    def step(self, b: int) -> float:
        """Length of `b` along its chain: to its main child's head, or its own length at a leaf."""
        c = self.main[b]
        return float(self.seg[c]) if c >= 0 else float(np.linalg.norm(self.tails[b] - self.heads[b]))


def _ancestors(parents: np.ndarray, b: int) -> list[int]:
    out = [b]
    while parents[out[-1]] >= 0:
        out.append(int(parents[out[-1]]))
    return out


def _lca(parents: np.ndarray, bones: list[int]) -> int:
    common = set(_ancestors(parents, bones[0]))
    for b in bones[1:]:
        common &= set(_ancestors(parents, b))
    if not common:
        raise RigError("the limbs and the head are not in one bone hierarchy; " + _FIX)
    return max(common)  # parent-first order: the deepest common ancestor has the largest index


def _within(parents: np.ndarray, b: int, top: int) -> bool:
    return top in _ancestors(parents, b)


def _between(parents: np.ndarray, top: int, bottom: int) -> list[int]:
    """Bones strictly between `top` and its descendant `bottom`, top-down."""
    up = _ancestors(parents, bottom)
    return up[1 : up.index(top)][::-1] if top in up[1:] else []


def _unit(v: np.ndarray) -> np.ndarray | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else None


def _limb_pairs(
    body: _Body, named: dict[str, int], up: np.ndarray | None
) -> tuple[dict[str, tuple[int, int]], str]:
    """The two largest pairs of mirror-image chains as {"legs": (root, root), "arms": ...}.

    Pairs below 30 % of the largest reach (eyes, breasts) or inside a larger pair's limbs
    (fingers, toes) are dropped. Which pair is the legs: the one holding named leg bones; else
    the one whose junction carries no other chain of its own (the arms' junction carries the
    head); else the lower one when `up` is given; else the longer one.
    """
    found = []
    for kids in body.children:
        twins = [(min(body.reach[a], body.reach[b]), a, b) for i, a in enumerate(kids) for b in kids[i + 1 :]]
        twins = [t for t in twins if t[0] > body.tiny and _mirrored(body, t[1], t[2])]
        if twins:
            found.append(max(twins))
    found.sort(reverse=True)
    kept: list[tuple[float, int, int]] = []
    for reach, a, b in found:
        nested = any(_within(body.parents, a, r) for _, *roots in kept for r in roots)
        if reach >= 0.3 * found[0][0] and not nested:
            kept.append((reach, a, b))
    if len(kept) < 2:
        listed = ", ".join(f"'{body.names[a]}'/'{body.names[b]}'" for _, a, b in kept) or "none"
        return {}, f"a humanoid has two pairs of mirror-image limbs, this skeleton has {len(kept)} ({listed})"
    first, second = kept[0][1:], kept[1][1:]
    votes = _votes(body, named, first) - _votes(body, named, second)
    headed = _carries_head(body, first, second), _carries_head(body, second, first)
    if votes:
        swap = votes < 0
    elif headed[0] != headed[1]:
        swap = headed[0]
    else:
        swap = up is not None and _end_height(body, second, up) < _end_height(body, first, up)
    return ({"legs": second, "arms": first} if swap else {"legs": first, "arms": second}), ""


def _carries_head(body: _Body, pair: tuple[int, int], other: tuple[int, int]) -> bool:
    """Whether the pair's junction has a sizeable chain of its own: not a limb of the pair, not
    leading to the other pair."""
    junction = int(body.parents[pair[0]])
    return any(
        c not in pair
        and not _within(body.parents, other[0], c)
        and body.seg[c] + body.reach[c] >= 0.1 * body.reach[pair[0]]
        for c in body.children[junction]
    )


def _mirrored(body: _Body, a: int, b: int) -> bool:
    """Two chains that match step by step (within 10 % of their reach) from the same junction."""
    ca, cb = body.chain(a), body.chain(b)
    if len(ca) != len(cb):
        return False
    tol = 0.1 * max(body.reach[a], body.reach[b])
    steps = np.array(
        [[body.seg[a], body.seg[b]]] + [[body.step(x), body.step(y)] for x, y in zip(ca, cb, strict=True)]
    )
    return bool(np.all(np.abs(steps[:, 0] - steps[:, 1]) <= tol))


def _votes(body: _Body, named: dict[str, int], roots: tuple[int, int]) -> int:
    """Named bones inside these chains: +1 for each leg role, -1 for each arm role."""
    score = 0
    for key, b in named.items():
        role = key.partition("_")[2]
        if any(_within(body.parents, b, r) for r in roots):
            score += (role in _LIMB_ROLES["legs"]) - (role in _LIMB_ROLES["arms"])
    return score


def _end_height(body: _Body, roots: tuple[int, int], up: np.ndarray) -> float:
    return float(np.mean([body.heads[body.chain(r)[-1]] @ up for r in roots]))


@dataclass
class _Pair:
    """The two chains of a limb (role -> bone); `by_name` when names gave both, left first."""

    chains: list[dict[str, int]]
    by_name: bool

    def each(self, role: str) -> list[int]:
        return [chain[role] for chain in self.chains]


def _limb_pair(
    body: _Body, named: dict[str, int], limb: str, roots: tuple[int, int] | None, problem: str
) -> _Pair:
    """The two chains of a limb: from names when they give both, else from topology."""
    keys = [f"{side}_{r}" for side in SIDES for r in _LIMBS[limb]]
    if all(k in named for k in keys):
        return _Pair([{r: named[f"{side}_{r}"] for r in _LIMBS[limb]} for side in SIDES], by_name=True)
    chains = [_chain_roles(body, body.chain(root), limb) for root in roots or ()]
    short = next((c for c in chains if len(c) < len(_LIMBS[limb])), None)
    if short is not None:
        lacking = _LIMBS[limb][len(short)]
        bones = "', '".join(body.names[b] for b in short.values())
        problem = f"the {limb[:-1]} chain '{bones}' ends before it"
        keys = [k for k in keys if k.endswith(lacking)] + keys
    if len(chains) < 2 or short is not None:
        missing = next(k for k in keys if k not in named)
        raise RigError(f"missing role '{missing}': no bone name matches it and {problem}; {_FIX}")
    return _Pair(chains, by_name=False)


def _chain_roles(body: _Body, chain: list[int], limb: str) -> dict[str, int]:
    """Roles along a limb chain: the two longest consecutive steps are thigh and shin (upper arm
    and forearm), the next bone the foot (hand); a chain under three bones gets what it has."""
    names = _LIMBS[limb]
    if len(chain) < 3:
        return dict(zip(names, chain, strict=False))
    steps = [body.step(b) for b in chain]
    i = max(range(len(chain) - 2), key=lambda k: steps[k] + steps[k + 1])
    return dict(zip(names, chain[i : i + 3], strict=True))


def _topology_head(body: _Body, limbs: dict[str, _Pair]) -> int:
    """The end of the chain that leaves the arms' junction and holds no limb."""
    arms = limbs["arms"].each("upper_arm")
    junction = _lca(body.parents, arms)
    limb_roots = arms + limbs["legs"].each("thigh")
    options = [c for c in body.children[junction] if not any(_within(body.parents, r, c) for r in limb_roots)]
    if not options:
        where = body.names[junction]
        raise RigError(
            f"missing role 'head': no bone name matches it and only the arms branch from '{where}'; {_FIX}"
        )
    b = max(options, key=lambda c: body.seg[c] + body.reach[c])
    while body.main[b] >= 0:
        nxt = int(body.main[b])
        rivals = [
            c for c in body.children[b] if c != nxt and body.seg[c] + body.reach[c] >= 0.5 * body.reach[b]
        ]
        # a face root at the head's own joint, or eyes and jaw beside the skull top, end the chain
        if body.seg[nxt] <= body.tiny or rivals:
            break
        b = nxt
    return b


def _centre(body: _Body, named: dict[str, int], limbs: dict[str, _Pair]) -> tuple[int, int, int]:
    """(pelvis, chest, head): named, else the chest where the arms and the head part and the
    pelvis where the legs and the chest part."""
    head = named["head"] if "head" in named else _topology_head(body, limbs)
    chest = named.get("chest", -1)
    if chest < 0:
        chest = _lca(body.parents, [*limbs["arms"].each("upper_arm"), head])
    pelvis = named.get("pelvis", -1)
    if pelvis < 0:
        pelvis = _lca(body.parents, [*limbs["legs"].each("thigh"), chest])
    _check_centre(body, pelvis, chest, head, limbs)
    return pelvis, chest, head


def _check_centre(body: _Body, pelvis: int, chest: int, head: int, limbs: dict[str, _Pair]) -> None:
    name = body.names
    if pelvis == chest:
        raise RigError(
            f"not a humanoid: the legs and the arms meet at one bone '{name[pelvis]}' with no spine; {_FIX}"
        )
    if not _within(body.parents, chest, pelvis):
        raise RigError(
            f"not a humanoid: the chest '{name[chest]}' is not below the pelvis '{name[pelvis]}'; {_FIX}"
        )
    for thigh in limbs["legs"].each("thigh"):
        if _within(body.parents, thigh, chest):
            raise RigError(
                f"not a humanoid: the leg '{name[thigh]}' hangs from the chest '{name[chest]}'; {_FIX}"
            )
    for role, b in [("head", head)] + [("upper_arm", a) for a in limbs["arms"].each("upper_arm")]:
        if b == chest or not _within(body.parents, b, chest):
            raise RigError(
                f"'{role}' ('{name[b]}') is not below the chest ('{name[chest]}'); fix the rig map"
            )


def _stance(
    body: _Body, legs: list[dict[str, int]], head: int, pelvis: int, chest: int, up: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray] | str:
    """(up, forward) when the pose stands upright, else why not.

    Upright: each leg (hip to ankle) within 45 deg of down, the chest and the head within 45 deg
    of up from the pelvis. Up, unless given, bisects the mean leg direction and pelvis-to-head.
    Forward is where the feet point (ankle to toe, or along the foot bone), levelled.
    """
    h = body.heads
    legs_up = [h[leg["thigh"]] - h[leg["foot"]] for leg in legs]
    to_head, to_chest = h[head] - h[pelvis], h[chest] - h[pelvis]
    if up is None:
        # two legs more than 90 deg apart do not stand (Bandai's BVH rest lays them out opposite)
        if _cosine(*legs_up) < 0.0:
            return "the legs do not hang the same way in this pose (a rest pose that does not stand?)"
        mean_leg = _unit(sum(v / np.linalg.norm(v) for v in legs_up))
        if _cosine(mean_leg, to_head) < _COS45:
            return "the head is not above the pelvis along the legs (a quadruped? a rest pose not standing?)"
        up = _unit(mean_leg + to_head / np.linalg.norm(to_head))
    if any(_cosine(v, up) < _COS45 for v in legs_up):
        return "a leg does not hang down from the hips in this pose"
    if _cosine(to_chest, up) < _COS45 or _cosine(to_head, up) < _COS45:
        return "the chest and head are not above the pelvis in this pose (a quadruped?)"
    toes = []
    for leg in legs:
        foot = leg["foot"]
        toe = body.main[foot]
        toes.append((h[toe] if toe >= 0 else body.tails[foot]) - h[foot])
    level = sum(v - (v @ up) * up for v in toes)
    forward = _unit(level)
    if forward is None or np.linalg.norm(level) < 0.2 * sum(np.linalg.norm(v) for v in toes):
        return "the feet do not point forward in this pose"
    return up, forward


def _cosine(a: np.ndarray, b: np.ndarray) -> float:
    ua, ub = _unit(a), _unit(b)
    return -1.0 if ua is None or ub is None else float(ua @ ub)


def _assign_sides(
    body: _Body,
    named: dict[str, int],
    limb: str,
    pair: _Pair,
    pelvis: int,
    stance: tuple[np.ndarray, np.ndarray] | str,
    notes: list[str],
) -> tuple[dict[str, int], dict[str, int]]:
    """(left, right) role dicts of a limb: sides from names where they say, else from geometry
    (left = up x forward, as seen by the character)."""
    chains = pair.chains
    geometric = None
    if not isinstance(stance, str):
        left_dir = np.cross(*stance)
        offsets = [
            np.mean([(body.heads[b] - body.heads[pelvis]) @ left_dir for b in c.values()]) for c in chains
        ]
        if abs(offsets[0] - offsets[1]) > 0.02 * max(body.reach[chains[0][_LIMBS[limb][0]]], body.tiny):
            geometric = 0 if offsets[0] > offsets[1] else 1
    disagree = f"bone names put the left {limb[:-1]} on the right of the body (up x forward); names kept"
    if pair.by_name:
        if geometric == 1:
            notes.append(disagree)
        return chains[0], chains[1]
    voted = _side_by_names(body, named, limb, chains)
    if voted is None and geometric is None:
        why = stance if isinstance(stance, str) else "the two chains lie level across the body"
        raise RigError(
            f"cannot tell the left {limb[:-1]} from the right: no bone names say it and {why}; "
            f"pass pose= a standing frame, or {_FIX}"
        )
    left = voted if voted is not None else geometric
    if voted is not None and geometric is not None and voted != geometric:
        notes.append(disagree)
    return chains[left], chains[1 - left]


def _side_by_names(body: _Body, named: dict[str, int], limb: str, chains: list[dict[str, int]]) -> int | None:
    """Which chain (0 or 1) holds the named left bones of this limb, or None when names say nothing."""
    roots = [c[_LIMBS[limb][0]] for c in chains]
    votes = {0: 0, 1: 0}
    for key, b in named.items():
        side, _, role = key.partition("_")
        if side not in SIDES or role not in _LIMB_ROLES[limb]:
            continue
        for i, root in enumerate(roots):
            if _within(body.parents, b, root) or _within(body.parents, root, b):
                votes[i] += 1 if side == "left" else -1
    if votes[0] == votes[1]:
        return None
    return 0 if votes[0] > votes[1] else 1


def _sided_roles(
    body: _Body,
    named: dict[str, int],
    limbs: dict[str, _Pair],
    pelvis: int,
    chest: int,
    stance: tuple[np.ndarray, np.ndarray] | str,
    notes: list[str],
) -> tuple[dict[str, int], dict[str, int]]:
    """Left and right role -> bone: each limb's chains put on their sides, named bones over
    topology's, then the clavicles and toes added."""
    sided: tuple[dict[str, int], dict[str, int]] = ({}, {})
    for limb, pair in limbs.items():
        chains = _assign_sides(body, named, limb, pair, pelvis, stance, notes)
        for side, chain, roles in zip(SIDES, chains, sided, strict=True):
            keys = {r: f"{side}_{r}" for r in _LIMB_ROLES[limb]}
            roles.update(chain | {r: named[k] for r, k in keys.items() if k in named})
    for roles in sided:
        _complete_side(body, roles, chest)
    return sided


def _complete_side(body: _Body, roles: dict[str, int], chest: int) -> None:
    """Add the clavicle (the first bone from the chest to the upper arm) and the toe (the foot's
    next bone on its chain, unless it is an end marker) where names gave none."""
    if "clavicle" not in roles:
        path = _between(body.parents, chest, roles["upper_arm"])
        if path:
            roles["clavicle"] = path[0]
    if "toe" not in roles:
        toe = int(body.main[roles["foot"]])
        if toe >= 0 and not _END_WORDS & set(_words(body.names[toe])):
            roles["toe"] = toe


def _validate(body: _Body, rig: RigMap) -> None:
    """Every role below the one it hangs from, left and right apart, no bone twice."""
    name = body.names
    bones = rig.bones()
    for side in SIDES:
        links = [(f"{side}_{a}", f"{side}_{b}") for a, b in CHAIN_LINKS] + [("pelvis", f"{side}_thigh")]
        links += [("chest", f"{side}_clavicle"), ("chest", f"{side}_upper_arm")]
        for top, low in links:
            if top in bones and low in bones and not _is_below(body, bones[low], bones[top]):
                raise RigError(
                    f"'{low}' ('{name[bones[low]]}') is not below '{top}' ('{name[bones[top]]}') "
                    "in the hierarchy; fix the rig map"
                )
    if rig.neck is not None and rig.neck not in _between(body.parents, rig.chest, rig.head):
        raise RigError(f"'neck' ('{name[rig.neck]}') is not between the chest and the head; fix the rig map")
    for role in ("thigh", "upper_arm"):
        a, b = rig.left[role], rig.right[role]
        if _within(body.parents, a, b) or _within(body.parents, b, a):
            raise RigError(
                f"left and right '{role}' ('{name[a]}', '{name[b]}') are one chain; fix the rig map"
            )
    seen: dict[int, str] = {}
    for key, b in bones.items():
        if b in seen:
            raise RigError(f"bone '{name[b]}' is both '{seen[b]}' and '{key}'; fix the rig map")
        seen[b] = key


def _is_below(body: _Body, low: int, top: int) -> bool:
    return low != top and _within(body.parents, low, top)
