"""What a resumable output was made with: the policy, by its content digest and the name given.

``policy_ref(policy, name)`` is the record every manifest keeps (``{"name", "digest"}``; the
digest is ``LoadedPolicy.digest``, ``jaxsat.policy.policy_digest``: one SHA-256 of the
weights, the network and the controller constants, the same whether the policy was named by a
shipped name, a policy folder, a training run folder or a checkpoint). ``check_same_policy``
refuses to continue an output under another policy, in one line naming both. Plain Python.
"""

from __future__ import annotations

__all__ = ["PolicyMismatch", "check_same_policy", "policy_ref"]

#: The name of the policy a command runs when none is given (``load_policy(None)``).
DEFAULT_POLICY_NAME = "ll_ppo"


class PolicyMismatch(ValueError):
    """An output made under one policy, continued under another."""


def policy_ref(policy, name=None) -> dict:
    """{"name": the name given ('' when none), "digest": the policy's digest}.

    policy: a LoadedPolicy (anything with ``.digest``); a plain callable has no identity ('')."""
    return {
        "name": "" if name is None else str(name),
        "digest": str(getattr(policy, "digest", "") or ""),
    }


def _shown(ref) -> str:
    if isinstance(ref, dict):
        return f"{ref.get('name') or '(unnamed)'} (digest {ref.get('digest') or 'none'})"
    if ref is None:
        return "an unrecorded policy (written before outputs recorded it)"
    return f"a policy recorded as {ref!r}"  # a manifest written before the digest


def check_same_policy(what: str, recorded, current: dict) -> None:
    """Raise PolicyMismatch unless ``recorded`` (a manifest's ``policy`` entry) has the digest
    of ``current`` (``policy_ref``). what: the output, as the message names it."""
    if isinstance(recorded, dict) and recorded.get("digest") == current["digest"]:
        return
    raise PolicyMismatch(
        f"{what} was made with policy {_shown(recorded)}, not {_shown(current)}: continue it "
        "with that policy, or choose another output (or delete it)"
    )
