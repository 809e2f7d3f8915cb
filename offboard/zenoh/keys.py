"""Key expressions of PX4's Zenoh bridge (the rmw_zenoh layout): liveliness tokens and data keys.

PX4 declares one liveliness token for itself and one per topic it publishes or subscribes::

    @ros2_lv/<domain>/<zid>/0/0/NN/%/%/px4_<guid>                                                      (the node)
    @ros2_lv/<domain>/<zid>/0/11/MS/%/%/px4_<guid>/%fmu%in%<topic>/px4_msgs::msg::dds_::<Type>_/RIHS01_<hash>/::,7:,:,:,,

``MS``: PX4 subscribes (an input of PX4's), ``MP``: PX4 publishes; ``%`` stands for ``/`` in the topic; ``%`` alone
is an empty enclave or namespace. The samples themselves travel on the data key
``<domain>/fmu/in/<topic>/px4_msgs::msg::dds_::<Type>_/RIHS01_<hash>``. The hash depends on the message
definition and the build: take it from the token, never hard-code it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = [
    "LIVELINESS_ALL",
    "LIVELINESS_PREFIX",
    "TYPE_PREFIX",
    "DataKey",
    "NodeToken",
    "TokenError",
    "TopicToken",
    "data_key",
    "output_wildcard",
    "parse_data_key",
    "parse_token",
]

LIVELINESS_PREFIX = "@ros2_lv"
LIVELINESS_ALL = "@ros2_lv/**"
TYPE_PREFIX = "px4_msgs::msg::dds_::"
HASH_PREFIX = "RIHS01_"
PX4_QOS = "::,7:,:,:,,"  # reliable, keep last 7, as PX4 declares it
_HEX = set("0123456789abcdef")

Role = Literal["MS", "MP"]


class TokenError(ValueError):
    """A key expression that is not of the rmw_zenoh form this module reads; the message says which part."""


def _check_hash(type_hash: str, where: str) -> str:
    if len(type_hash) != 64 or not set(type_hash) <= _HEX:
        raise TokenError(f"{where}: type hash {type_hash!r} is not 64 lowercase hex digits")
    return type_hash


def _check_topic(topic: str, where: str) -> str:
    if not topic.startswith("/") or topic.endswith("/") or "//" in topic or "%" in topic or "*" in topic:
        raise TokenError(f"{where}: topic {topic!r} must be an absolute ROS topic such as /fmu/in/vehicle_status")
    return topic


def _check_domain(domain: int, where: str) -> int:
    if not 0 <= domain <= 232:
        raise TokenError(f"{where}: ROS domain {domain} must be 0..232")
    return domain


def _split_type(segment: str, where: str) -> str:
    if not (segment.startswith(TYPE_PREFIX) and segment.endswith("_")):
        raise TokenError(f"{where}: type {segment!r} is not of the form {TYPE_PREFIX}<Type>_")
    name = segment[len(TYPE_PREFIX) : -1]
    if not name.isidentifier():
        raise TokenError(f"{where}: type name {name!r} is not an identifier")
    return name


def _split_hash(segment: str, where: str) -> str:
    if not segment.startswith(HASH_PREFIX):
        raise TokenError(f"{where}: {segment!r} is not {HASH_PREFIX}<64 hex digits>")
    return _check_hash(segment[len(HASH_PREFIX) :], where)


def data_key(domain: int, topic: str, type_name: str, type_hash: str) -> str:
    """The key PX4's samples of ``topic`` travel on: ``<domain><topic>/px4_msgs::msg::dds_::<Type>_/RIHS01_<hash>``."""
    _check_domain(domain, "data key")
    _check_topic(topic, "data key")
    _check_hash(type_hash, "data key")
    if not type_name.isidentifier():
        raise TokenError(f"data key: type name {type_name!r} is not an identifier")
    return f"{domain}{topic}/{TYPE_PREFIX}{type_name}_/{HASH_PREFIX}{type_hash}"


@dataclass(frozen=True)
class DataKey:
    """A parsed data key: ROS domain, topic (``/fmu/out/vehicle_odometry``), type name and type hash."""

    domain: int
    topic: str
    type_name: str
    type_hash: str

    @property
    def key(self) -> str:
        """The key expression again."""
        return data_key(self.domain, self.topic, self.type_name, self.type_hash)


def parse_data_key(key: str) -> DataKey:
    """Parse ``<domain>/<topic…>/px4_msgs::msg::dds_::<Type>_/RIHS01_<hash>``; a :class:`TokenError` if it is not."""
    parts = str(key).split("/")
    if len(parts) < 4:
        raise TokenError(f"data key {key!r} has too few parts: <domain>/<topic>/<type>/<hash>")
    if not parts[0].isdigit():
        raise TokenError(f"data key {key!r}: domain {parts[0]!r} is not a number")
    domain = _check_domain(int(parts[0]), f"data key {key!r}")
    type_name = _split_type(parts[-2], f"data key {key!r}")
    type_hash = _split_hash(parts[-1], f"data key {key!r}")
    topic = _check_topic("/" + "/".join(parts[1:-2]), f"data key {key!r}")
    return DataKey(domain, topic, type_name, type_hash)


def output_wildcard(name: str, domain: int | None = None) -> str:
    """A key expression matching PX4's output ``name`` of any type and hash: ``*/fmu/out/<name>/*/*``."""
    if not name.isidentifier():
        raise TokenError(f"output name {name!r} must be a uORB topic name such as vehicle_odometry")
    return f"{'*' if domain is None else _check_domain(domain, 'wildcard')}/fmu/out/{name}/*/*"


def _mangle(part: str) -> str:
    return part.replace("/", "%") if part else "%"


def _unmangle(part: str) -> str:
    return "" if part == "%" else part.replace("%", "/")


@dataclass(frozen=True)
class NodeToken:
    """A node's liveliness token: ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/NN/<enclave>/<namespace>/<name>``.

    Parameters
    ----------
    domain : int
        ROS domain id (PX4: 0).
    zid : str
        The Zenoh session id of the node's session (hex).
    name : str
        Node name (PX4: ``px4_<guid hex>``).
    nid, eid : int
        Node and entity ids (PX4: 0 and 0).
    enclave, namespace : str
        Empty for PX4 (``%`` in the key).
    """

    domain: int
    zid: str
    name: str
    nid: int = 0
    eid: int = 0
    enclave: str = ""
    namespace: str = ""

    @property
    def is_px4(self) -> bool:
        """Whether the node is a PX4 (its name starts with ``px4_``)."""
        return self.name.startswith("px4_")

    @property
    def key(self) -> str:
        """The token's key expression."""
        return (
            f"{LIVELINESS_PREFIX}/{self.domain}/{self.zid}/{self.nid}/{self.eid}/NN/{_mangle(self.enclave)}/"
            f"{_mangle(self.namespace)}/{self.name}"
        )


@dataclass(frozen=True)
class TopicToken:
    """A publisher's (``MP``) or subscriber's (``MS``) liveliness token, as PX4 declares them.

    Parameters
    ----------
    domain, zid, nid, eid, enclave, namespace : see :class:`NodeToken`
        (PX4: eid 11 for every topic).
    node : str
        The node name (``px4_<guid hex>``).
    role : {"MS", "MP"}
        ``MS``: the node subscribes to the topic; ``MP``: it publishes it.
    topic : str
        The ROS topic, ``/fmu/in/<name>`` or ``/fmu/out/<name>``.
    type_name : str
        The message type (``VehicleTorqueSetpoint``).
    type_hash : str
        The RIHS01 type hash (64 hex digits).
    qos : str
        The QoS segment, kept as received.
    """

    domain: int
    zid: str
    node: str
    role: Role
    topic: str
    type_name: str
    type_hash: str
    nid: int = 0
    eid: int = 11
    enclave: str = ""
    namespace: str = ""
    qos: str = PX4_QOS

    def __post_init__(self) -> None:
        if self.role not in ("MS", "MP"):
            raise TokenError(f"topic token role {self.role!r} must be MS (subscriber) or MP (publisher)")
        _check_domain(self.domain, "topic token")
        _check_topic(self.topic, "topic token")
        _check_hash(self.type_hash, "topic token")

    @property
    def name(self) -> str:
        """The topic's last part (``vehicle_odometry``)."""
        return self.topic.rsplit("/", 1)[1]

    @property
    def data_key(self) -> str:
        """The key the topic's samples travel on."""
        return data_key(self.domain, self.topic, self.type_name, self.type_hash)

    @property
    def key(self) -> str:
        """The token's key expression."""
        return (
            f"{LIVELINESS_PREFIX}/{self.domain}/{self.zid}/{self.nid}/{self.eid}/{self.role}/"
            f"{_mangle(self.enclave)}/{_mangle(self.namespace)}/{self.node}/{_mangle(self.topic)}/"
            f"{TYPE_PREFIX}{self.type_name}_/{HASH_PREFIX}{self.type_hash}/{self.qos}"
        )


def _int(text: str, what: str, key: str) -> int:
    if not text.isdigit():
        raise TokenError(f"liveliness token {key!r}: {what} {text!r} is not a number")
    return int(text)


def parse_token(key: str) -> NodeToken | TopicToken:
    """Parse a liveliness token of a node (``NN``), a publisher (``MP``) or a subscriber (``MS``).

    Raises
    ------
    TokenError
        Not an rmw_zenoh liveliness token, or one of another kind (services, clients); the message says which
        part did not fit.
    """
    text = str(key)
    parts = text.split("/")
    if parts[0] != LIVELINESS_PREFIX:
        raise TokenError(f"{text!r} is not a liveliness token (it does not start with {LIVELINESS_PREFIX}/)")
    if len(parts) < 9:
        raise TokenError(f"liveliness token {text!r} has {len(parts)} parts, a node's has 9")
    domain = _check_domain(_int(parts[1], "domain", text), f"liveliness token {text!r}")
    zid = parts[2]
    if not zid or not set(zid) <= _HEX:
        raise TokenError(f"liveliness token {text!r}: zid {zid!r} is not hex")
    nid = _int(parts[3], "node id", text)
    eid = _int(parts[4], "entity id", text)
    kind = parts[5]
    enclave, namespace, node = _unmangle(parts[6]), _unmangle(parts[7]), parts[8]
    if kind == "NN":
        if len(parts) != 9:
            raise TokenError(f"node token {text!r} has {len(parts)} parts, a node's has 9")
        return NodeToken(domain, zid, node, nid, eid, enclave, namespace)
    if kind not in ("MS", "MP"):
        raise TokenError(f"liveliness token {text!r}: entity kind {kind!r} is not NN, MP or MS")
    if len(parts) != 13:
        raise TokenError(f"topic token {text!r} has {len(parts)} parts, a publisher's or subscriber's has 13")
    where = f"liveliness token {text!r}"
    topic = _unmangle(parts[9])
    _check_topic(topic, where)
    return TopicToken(
        domain=domain,
        zid=zid,
        node=node,
        role=kind,  # type: ignore[arg-type]
        topic=topic,
        type_name=_split_type(parts[10], where),
        type_hash=_split_hash(parts[11], where),
        nid=nid,
        eid=eid,
        enclave=enclave,
        namespace=namespace,
        qos=parts[12],
    )
