"""The network between the vessels: message rate, delay, packet loss and event triggering.

Each vessel broadcasts a message to the vessels that hear it (the formation law's graph,
:class:`shoal.guidance.formation.ReferenceLinks`) at every message tick, t_k = k T_m with
T_m = 1 / ``rate`` (a whole number of plant steps dt; every step when ``rate`` is None).
A message carries the sender's measured position and velocity (x, y, x_dot, y_dot) and,
from its own reference, the heading, yaw rate and accelerations (the formation's orientation
and the feed-forward its neighbours use), stamped with the send time; with
``Consensus(share="reference")`` the sender's whole reference instead. On every link
(j -> i) each message independently

- is lost, with the link's loss model (:class:`BernoulliLoss`: probability p;
  :class:`GilbertElliottLoss`: a two-state Markov chain per link, Gilbert 1960,
  Elliott 1963), or else
- arrives after ``delay + jitter U``, U ~ uniform(0, 1), resolved to the plant step (it
  is delivered at the first step t_n >= t_send + delay).

A receiver keeps the newest message it has received from each sender (by send stamp; an
older message arriving late is discarded) and uses it until a newer one arrives
(zero-order hold). Until the first message from a sender arrives, that sender is not
heard; a vessel that hears no one and is not pinned holds its station (its reference is its
pose at the start of the run).

With an :class:`EventTrigger` a vessel sends at a tick only if its state has moved from the
last message it sent by more than a threshold (Tabuada 2007; Dimarogonas, Frazzoli,
Johansson 2012): then between ticks every receiver's copy of it is within the threshold of
the state at the last tick, up to delay and loss. Every random draw is a counter-based
hash of (seed, receiver, sender, message index) (:mod:`shoal.engine.rng`), so the same seed
gives the same losses and delays on every run and thread count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["BernoulliLoss", "GilbertElliottLoss", "EventTrigger", "Link", "Network"]


def _number(owner: str, name: str, v, low: float = 0.0, high: float = math.inf,
            open_high: bool = False) -> float:  # fmt: skip
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ValueError(f"{owner}.{name} must be a finite number, got {v!r}")
    if not (low <= v and (v < high if open_high else v <= high)):
        bound = f"[{low:g}, {high:g}{')' if open_high else ']'}"
        raise ValueError(f"{owner}.{name} must be in {bound}, got {v!r}")
    return float(v)


@dataclass(frozen=True)
class BernoulliLoss:
    """Each message on each link is lost with probability ``p`` (0 <= p < 1), independently."""

    p: float

    def __post_init__(self) -> None:
        _number("BernoulliLoss", "p", self.p, 0.0, 1.0, open_high=True)

    @property
    def mean_loss(self) -> float:
        return float(self.p)


@dataclass(frozen=True)
class GilbertElliottLoss:
    """Bursty loss: each link is in a good or a bad state, a Markov chain stepped at each
    message; a message is lost with probability ``loss_good`` or ``loss_bad``. The chain
    goes good -> bad with probability ``p_good_bad`` and bad -> good with ``p_bad_good``
    at each message, and starts in its stationary distribution.

    Long-run loss rate: (p_good_bad loss_bad + p_bad_good loss_good) / (p_good_bad +
    p_bad_good); mean burst length in the bad state: 1 / p_bad_good messages.
    """

    p_good_bad: float
    p_bad_good: float
    loss_good: float = 0.0
    loss_bad: float = 1.0

    def __post_init__(self) -> None:
        _number("GilbertElliottLoss", "p_good_bad", self.p_good_bad, 0.0, 1.0)
        _number("GilbertElliottLoss", "p_bad_good", self.p_bad_good, 0.0, 1.0)
        if not self.p_bad_good > 0:
            raise ValueError(
                "GilbertElliottLoss.p_bad_good must be positive: with 0 a link that goes bad "
                "never recovers"
            )
        _number("GilbertElliottLoss", "loss_good", self.loss_good, 0.0, 1.0, open_high=True)
        _number("GilbertElliottLoss", "loss_bad", self.loss_bad, 0.0, 1.0)

    @property
    def bad_fraction(self) -> float:
        """The stationary probability of the bad state."""
        return self.p_good_bad / (self.p_good_bad + self.p_bad_good)

    @property
    def mean_loss(self) -> float:
        b = self.bad_fraction
        return (1.0 - b) * self.loss_good + b * self.loss_bad


@dataclass(frozen=True)
class EventTrigger:
    """Send at a tick only if the state moved since the last message sent by more than
    ``position`` (m, Euclidean), or ``heading`` (rad) or ``velocity`` (m/s, Euclidean over
    the earth-frame velocity), each None to ignore it. The first message is always sent."""

    position: float | None = None
    heading: float | None = None
    velocity: float | None = None

    def __post_init__(self) -> None:
        given = 0
        for name in ("position", "heading", "velocity"):
            v = getattr(self, name)
            if v is not None:
                _number("EventTrigger", name, v, 0.0)
                given += 1
        if not given:
            raise ValueError(
                "EventTrigger needs at least one threshold: position (m), heading (rad) or "
                "velocity (m/s)"
            )


@dataclass(frozen=True)
class Link:
    """One link's own settings, where they differ from the network's: the link from vessel
    ``sender`` to vessel ``receiver`` (0-based; an edge of the formation's graph). Each of
    ``delay`` (s), ``jitter`` (s) and ``loss`` left None is the network's; a lossless link
    in a lossy network is ``loss=BernoulliLoss(0)``."""

    sender: int
    receiver: int
    delay: float | None = None
    jitter: float | None = None
    loss: BernoulliLoss | GilbertElliottLoss | None = None

    def __post_init__(self) -> None:
        for name in ("sender", "receiver"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"Link.{name} must be a vessel index >= 0, got {v!r}")
        if self.sender == self.receiver:
            raise ValueError(f"Link: vessel {self.sender} cannot send to itself")
        for name in ("delay", "jitter"):
            if getattr(self, name) is not None:
                _number("Link", name, getattr(self, name), 0.0, 3600.0)
        if self.loss is not None and not isinstance(self.loss, BernoulliLoss | GilbertElliottLoss):
            raise TypeError(
                f"Link.loss must be a BernoulliLoss, a GilbertElliottLoss or None (the "
                f"network's), got {type(self.loss).__name__}"
            )


@dataclass(frozen=True)
class Network:
    """The links' behaviour (the same for every link; each link draws its own losses and
    delays).

    Attributes:
        rate: messages per second each vessel sends (Hz); None: one every plant step.
        delay: the constant part of the delay (s).
        jitter: the random part (s): delay + jitter U, U ~ uniform(0, 1).
        loss: :class:`BernoulliLoss`, :class:`GilbertElliottLoss`, or None (no loss).
        trigger: :class:`EventTrigger`, or None (send at every tick).
        seed: seeds the losses and the jitter (>= 0).
        links: :class:`Link` settings of single links (their delay, jitter or loss), the
            others take the network's.
        predict: a receiver extrapolates each message it holds by its age, at constant
            acceleration (p + v a + acc a^2 / 2 for age a), before using it; False (the
            default): it uses the message as it is (zero-order hold), the textbook
            consensus with delay.
    """

    rate: float | None = None
    delay: float = 0.0
    jitter: float = 0.0
    loss: BernoulliLoss | GilbertElliottLoss | None = None
    trigger: EventTrigger | None = None
    seed: int = 0
    predict: bool = False
    links: tuple[Link, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "links", tuple(self.links))
        seen = set()
        for k, link in enumerate(self.links):
            if not isinstance(link, Link):
                raise TypeError(f"Network.links[{k}] must be a Link, got {link!r}")
            if (link.sender, link.receiver) in seen:
                raise ValueError(
                    f"Network.links[{k}]: the link {link.sender} -> {link.receiver} is given twice"
                )
            seen.add((link.sender, link.receiver))
        if not isinstance(self.predict, bool):
            raise ValueError(f"Network.predict must be true or false, got {self.predict!r}")
        if self.rate is not None:
            _number("Network", "rate", self.rate, 0.0)
            if not self.rate > 0:
                raise ValueError(f"Network.rate must be a positive rate in Hz, got {self.rate!r}")
        _number("Network", "delay", self.delay, 0.0, 3600.0)
        _number("Network", "jitter", self.jitter, 0.0, 3600.0)
        if self.loss is not None and not isinstance(self.loss, BernoulliLoss | GilbertElliottLoss):
            raise TypeError(
                f"Network.loss must be a BernoulliLoss, a GilbertElliottLoss or None, got "
                f"{type(self.loss).__name__}"
            )
        if self.trigger is not None and not isinstance(self.trigger, EventTrigger):
            raise TypeError(
                "Network.trigger must be an EventTrigger or None, got "
                f"{type(self.trigger).__name__}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"Network.seed must be a whole number >= 0, got {self.seed!r}")

    @property
    def ideal(self) -> bool:
        """Every message at every step, at once, intact."""
        return (self.rate is None and self.delay == 0 and self.jitter == 0
                and self.loss is None and self.trigger is None
                and not self.predict and not self.links)  # fmt: skip

    def link(self, sender: int, receiver: int) -> tuple[float, float, object]:
        """(delay, jitter, loss) of the link from ``sender`` to ``receiver``."""
        for link in self.links:
            if (link.sender, link.receiver) == (sender, receiver):
                return (self.delay if link.delay is None else link.delay,
                        self.jitter if link.jitter is None else link.jitter,
                        self.loss if link.loss is None else link.loss)  # fmt: skip
        return self.delay, self.jitter, self.loss

    @property
    def longest_delay(self) -> float:
        """The longest delay + jitter of any link (s)."""
        return max([self.delay + self.jitter]
                   + [sum(self.link(k.sender, k.receiver)[:2]) for k in self.links])  # fmt: skip

    def summary(self) -> str:
        parts = [f"{self.rate:g} Hz" if self.rate else "every step"]
        if self.delay or self.jitter:
            parts.append(
                f"delay {self.delay:g} s" + (f" + up to {self.jitter:g} s" if self.jitter else "")
            )
        if isinstance(self.loss, BernoulliLoss):
            parts.append(f"loss {100 * self.loss.p:g}% (Bernoulli)")
        elif isinstance(self.loss, GilbertElliottLoss):
            parts.append(f"loss {100 * self.loss.mean_loss:.3g}% (Gilbert-Elliott)")
        if self.trigger is not None:
            t = self.trigger
            th = [f"{n} {getattr(t, n):g}" for n in ("position", "heading", "velocity")
                  if getattr(t, n) is not None]  # fmt: skip
            parts.append("event-triggered (" + ", ".join(th) + ")")
        if self.predict:
            parts.append("messages extrapolated by their age")
        if self.links:
            n = len(self.links)
            parts.append(f"{n} link{'s' * (n > 1)} with {'their' if n > 1 else 'its'} own settings")
        return ", ".join(parts)
