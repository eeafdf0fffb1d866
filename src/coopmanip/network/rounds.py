"""Message rounds over the communication graph: the wiring between robots.

A round moves every robot's outgoing message (a fixed-size float64 record) into the inbox
slot that each neighbour keeps for it. Nothing else crosses between robots.

- **latency** ``L >= 1`` rounds: a message sent in round ``r`` is seen in round ``r + L``.
- **period** ``P >= 1`` control steps per round (rounds at a lower rate than control).
- **loss** ``p`` in ``[0, 1)``: each (sender, receiver) delivery is dropped i.i.d. with
  probability ``p`` (seeded); a dropped message leaves the receiver with the last one it
  got from that neighbour.

Only a message's live floats ``0 .. msg[MSG_LEN]-1`` are copied (the sender says how many
are in use this round); the receiver's slot keeps its older values beyond them.

Inbox slot ``k`` of robot ``i`` holds neighbour ``indices[indptr[i] + k]`` (CSR order, i.e.
neighbours sorted by index). A robot identifies senders by the id field of the message.
"""

from __future__ import annotations

import numpy as np

from coopmanip._jit import njit, njit_inline
from coopmanip.robot import layout as L

__all__ = ["deliver", "deliver_to", "history_depth"]


def history_depth(latency: int) -> int:
    """Number of past rounds of outboxes the network keeps for ``latency`` rounds: one more
    than the latency, so the outboxes written in round ``r`` never go into the slot that
    round ``r`` delivers from. A robot can then receive its messages just before it steps
    (and robots of one round can step in any order, or at once on several threads)."""
    return max(int(latency), 1) + 1


@njit_inline
def deliver_to(
    i: int,
    src: np.ndarray,
    indptr: np.ndarray,
    indices: np.ndarray,
    inbox_i: np.ndarray,
    loss: float,
    u: np.ndarray,
) -> None:
    """Deliver to robot ``i`` the messages of one past round.

    ``src`` (n, w): the outboxes of the round delivered; ``inbox_i`` (max_degree, w): robot
    ``i``'s inbox, updated in place; ``indptr, indices, loss, u`` as for :func:`deliver`.
    """
    start = indptr[i]
    width = inbox_i.shape[1]
    for k in range(indptr[i + 1] - start):
        if loss > 0.0 and u[start + k] < loss:
            continue
        j = indices[start + k]
        w = int(src[j, L.MSG_LEN])
        if w <= 0 or w > width:  # no live length given: the whole record
            w = width
        for f in range(w):
            inbox_i[k, f] = src[j, f]


@njit
def deliver(
    r: int,
    hist: np.ndarray,
    latency: int,
    indptr: np.ndarray,
    indices: np.ndarray,
    inbox: np.ndarray,
    loss: float,
    u: np.ndarray,
) -> None:
    """Deliver, at round ``r``, the messages sent in round ``r - latency``.

    Parameters
    ----------
    r : current round index (0-based).
    hist : (depth, n, w) outboxes of past rounds; round ``q`` is at ``hist[q % depth]``.
    latency : rounds (>= 1).
    indptr, indices : CSR neighbour lists of the graph (int64).
    inbox : (n, max_degree, w) receivers' inboxes, updated in place.
    loss : drop probability per delivery.
    u : (2E,) uniform draws in [0, 1), one per delivery in CSR order (robot ``i``'s slot
        ``k`` is ``u[indptr[i] + k]``); the delivery is dropped when ``u < loss``.
    """
    q = r - latency
    if q < 0:
        return
    src = hist[q % hist.shape[0]]
    for i in range(inbox.shape[0]):
        deliver_to(i, src, indptr, indices, inbox[i], loss, u)
