"""The ROS 2 conventions on DDS, as ``rmw_cyclonedds_cpp`` (Humble, Jazzy) applies them.

What a ROS 2 peer expects of another participant (``rmw_node.cpp``, ``rmw_dds_common``):

- the participant's USER_DATA is ``enclave=/;`` (ROS 2 ignores participants without an enclave);
- a topic ``/a/b`` is the DDS topic ``rt/a/b``; its type name is ``pkg::msg::dds_::Name_``
  (:func:`flatrack.ros2.messages.dds_type_name`), the data plain CDR;
- the default QoS is reliable, keep last 10, volatile, automatic liveliness, and writers do not
  dispose instances when deleted (``writer_data_lifecycle`` autodispose off);
- each endpoint's USER_DATA is ``typehash=RIHS01_<hex>;`` from Iron on (Jazzy), empty on Humble;
- nodes are learnt from the topic ``ros_discovery_info`` (no ``rt/`` prefix; reliable, transient
  local, keep last 1): one ``rmw_dds_common/ParticipantEntitiesInfo`` per participant, whose gids
  are the DDS GUIDs (16 bytes, zero-padded to the 24 of Humble's Gid).

ROS 2's own participants advertise no XTypes type information, and a Cyclone DDS 0.10 peer (the
one Humble and Jazzy ship) can crash when both sides advertise it (the node's issue records the
pitfall). Cyclone DDS's Python binding 11.0.1 gives every topic type information and has no
setting to withhold it (``Compatibility/IgnoreTypeInformation`` filters what is *received*), so
:func:`withhold_type_information` removes it from the topic's type before any reader or writer
exists: the library copies it into an endpoint's discovery data only when the type has some
(``ddsi_entity.c``). ``tests/test_ros2_wire.py`` reads a peer's discovery trace to check that none
is advertised.

Cyclone DDS reads its configuration from ``CYCLONEDDS_URI`` as usual (docs/ros2.md shows a
loopback-only one, the safe setting for tests).
"""

from __future__ import annotations

import ctypes
import struct
from dataclasses import dataclass

from flatrack.errors import FlatrackError
from flatrack.extras import require
from flatrack.ros2.messages import message_type
from flatrack.ros2.typehash import user_data_entry

__all__ = ["LOOPBACK_CONFIG", "ROS_TOPIC_PREFIX", "DISCOVERY_TOPIC", "DEFAULT_DEPTH", "Participant", "withhold_type_information",
           "gid_bytes", "take_valid"]

#: A Cyclone DDS configuration (for ``CYCLONEDDS_URI``) that keeps all traffic on this machine:
#: the loopback interface only, no multicast, discovery by unicast to 127.0.0.1 (participant
#: indices are allocated so that peers on the same machine find each other's ports). The safe
#: setting for tests and benchmarks.
LOOPBACK_CONFIG = ('<CycloneDDS><Domain><General><Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>'
                   '<AllowMulticast>false</AllowMulticast></General><Discovery><ParticipantIndex>auto'
                   '</ParticipantIndex><Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>')
#: Prefix of the DDS topic of a ROS 2 topic (``rmw_cyclonedds_cpp`` ``ROS_TOPIC_PREFIX``).
ROS_TOPIC_PREFIX = "rt"
#: The DDS topic on which ROS 2 participants publish their nodes.
DISCOVERY_TOPIC = "ros_discovery_info"
#: History depth of the ROS 2 default QoS profile (``rmw_qos_profile_default``).
DEFAULT_DEPTH = 10
_DISCOVERY_TYPE = "rmw_dds_common/msg/ParticipantEntitiesInfo"
_GID_BYTES = {"humble": 24, "jazzy": 16}


def _dds():
    return require("cyclonedds", feature="the ROS 2 node", extra="ros2")


def gid_bytes(entity, distro: str) -> list[int]:
    """The ROS 2 gid of a DDS entity: its 16-byte GUID, zero-padded to the distro's ``Gid`` length."""
    return list(entity.guid.bytes) + [0] * (_GID_BYTES[distro] - 16)


def take_valid(reader, most: int = 16) -> list:
    """Take up to ``most`` samples from ``reader``: the data ones (not the notices that a writer left)."""
    from cyclonedds.internal import InvalidSample  # noqa: PLC0415

    return [sample for sample in reader.take(most) if not isinstance(sample, InvalidSample)]


def withhold_type_information(topic) -> None:
    """Remove the XTypes type information from ``topic``'s type, so that its endpoints advertise none.

    The Python binding's type (``ddspy_sertype_t``, cyclonedds-python 11.0.1 ``pysertype.c``) holds
    the serialised type information and type map as ``(pointer, uint32 size)`` pairs; the
    library asks for them when an endpoint is created, and a size of 0 means none. The pair is
    found by its contents (the sizes, then the bytes behind the pointer), not by an offset, and
    its size set to 0; the library needs the information only while creating the topic, which is
    done. The bytes stay allocated (a few hundred per type, once).

    Raises
    ------
    FlatrackError
        The layout is not the one described (another version of the binding).
    """
    info, mapping = topic.data_type.__idl__._xt_bytedata
    lib = require("cyclonedds.internal", feature="the ROS 2 node", extra="ros2").load_cyclonedds()
    sertype = ctypes.c_void_p()
    if lib.dds_get_entity_sertype(ctypes.c_int32(topic._ref), ctypes.byref(sertype)) != 0 or not sertype.value:
        raise FlatrackError("cannot reach the topic's type in Cyclone DDS (dds_get_entity_sertype failed)")
    base, span = sertype.value, 1024
    raw = ctypes.string_at(base, span)
    for offset in range(0, span - 32, 8):
        size_info, = struct.unpack_from("<I", raw, offset + 8)
        size_map, = struct.unpack_from("<I", raw, offset + 24)
        if size_info not in (len(info), 0) or size_map not in (len(mapping), 0) or (size_info, size_map) == (0, 0):
            continue
        pointer, = struct.unpack_from("<Q", raw, offset)
        if pointer and ctypes.string_at(pointer, len(info)) == info:
            ctypes.c_uint32.from_address(base + offset + 8).value = 0
            return
    if any(struct.unpack_from("<II", raw, offset + 8) == (0, 0) for offset in range(0, span - 32, 8)):
        return  # a type shared with a topic already stripped
    raise FlatrackError("cannot find the type information in Cyclone DDS's type: the installed cyclonedds is "
                        "not the one flatrack[ros2] pins (11.0.1)")


@dataclass
class _NodeEndpoints:
    readers: list
    writers: list


class Participant:
    """A DDS participant that ROS 2 sees as hosting one node.

    Parameters
    ----------
    domain_id : int
        DDS domain, 0 to 232 (ROS_DOMAIN_ID).
    distro : {"humble", "jazzy"}
    node_name, namespace : str
        The node's name and namespace (``"/"``), as ``ros2 node list`` shows them.
    """

    def __init__(self, domain_id: int, distro: str, node_name: str, namespace: str = "/"):
        _dds()
        from cyclonedds.core import Policy, Qos  # noqa: PLC0415 (the extra is checked above)
        from cyclonedds.domain import DomainParticipant  # noqa: PLC0415

        self.distro = distro
        self.node_name, self.namespace = node_name, namespace
        self._policy, self._qos = Policy, Qos
        self.participant = DomainParticipant(domain_id, qos=Qos(Policy.Userdata(data=b"enclave=/;")))
        self._topics: dict[str, object] = {}
        self._endpoints = _NodeEndpoints([], [])
        self._discovery_writer = self._writer(DISCOVERY_TOPIC, _DISCOVERY_TYPE, depth=1, transient_local=True)

    def _topic(self, dds_name: str, type_name: str):
        if dds_name not in self._topics:
            from cyclonedds.topic import Topic  # noqa: PLC0415

            topic = Topic(self.participant, dds_name, message_type(type_name, self.distro))
            withhold_type_information(topic)
            self._topics[dds_name] = topic
        return self._topics[dds_name]

    def _endpoint_qos(self, type_name: str, depth: int, transient_local: bool):
        p = self._policy
        durability = p.Durability.TransientLocal if transient_local else p.Durability.Volatile
        policies = [p.Reliability.Reliable(max_blocking_time=100_000_000), p.History.KeepLast(depth), durability,
                    p.Liveliness.Automatic(lease_duration=2 ** 63 - 1), p.WriterDataLifecycle(autodispose=False)]
        if transient_local:
            policies.append(p.DurabilityService(cleanup_delay=0, history=p.History.KeepLast(depth), max_samples=-1,
                                                max_instances=-1, max_samples_per_instance=-1))
        entry = user_data_entry(type_name, self.distro)
        if entry:
            policies.append(p.Userdata(data=entry))
        return self._qos(*policies)

    def _writer(self, dds_name: str, type_name: str, *, depth: int = DEFAULT_DEPTH, transient_local: bool = False):
        from cyclonedds.pub import DataWriter  # noqa: PLC0415

        return DataWriter(self.participant, self._topic(dds_name, type_name),
                          qos=self._endpoint_qos(type_name, depth, transient_local))

    def publisher(self, topic: str, type_name: str, *, depth: int = DEFAULT_DEPTH):
        """A DDS writer of ROS 2 topic ``topic`` (``/cmd_vel``) with message type ``type_name``."""
        writer = self._writer(ROS_TOPIC_PREFIX + topic, type_name, depth=depth)
        self._endpoints.writers.append(writer)
        return writer

    def subscription(self, topic: str, type_name: str, *, depth: int = DEFAULT_DEPTH, listener=None):
        """A DDS reader of ROS 2 topic ``topic``; ``listener`` a ``cyclonedds.core.Listener``."""
        from cyclonedds.sub import DataReader  # noqa: PLC0415

        reader = DataReader(self.participant, self._topic(ROS_TOPIC_PREFIX + topic, type_name),
                            qos=self._endpoint_qos(type_name, depth, False), listener=listener)
        self._endpoints.readers.append(reader)
        return reader

    def discovery_reader(self, listener=None):
        """A reader of ``ros_discovery_info`` (the nodes of the other participants)."""
        from cyclonedds.sub import DataReader  # noqa: PLC0415

        qos = self._endpoint_qos(_DISCOVERY_TYPE, 1, True)
        return DataReader(self.participant, self._topic(DISCOVERY_TOPIC, _DISCOVERY_TYPE), qos=qos, listener=listener)

    def announce(self) -> None:
        """Publish the node and its endpoints on ``ros_discovery_info`` (call after creating them all)."""
        gid_type = message_type("rmw_dds_common/msg/Gid", self.distro)
        node_type = message_type("rmw_dds_common/msg/NodeEntitiesInfo", self.distro)
        info_type = message_type(_DISCOVERY_TYPE, self.distro)
        node = node_type(node_namespace=self.namespace, node_name=self.node_name,
                         reader_gid_seq=[gid_type(data=gid_bytes(r, self.distro)) for r in self._endpoints.readers],
                         writer_gid_seq=[gid_type(data=gid_bytes(w, self.distro)) for w in self._endpoints.writers])
        self._discovery_writer.write(info_type(gid=gid_type(data=gid_bytes(self.participant, self.distro)),
                                               node_entities_info_seq=[node]))

    def close(self) -> None:
        """Say the node is gone (an empty node list on ``ros_discovery_info``) and delete the participant."""
        gid_type = message_type("rmw_dds_common/msg/Gid", self.distro)
        info_type = message_type(_DISCOVERY_TYPE, self.distro)
        try:
            self._discovery_writer.write(info_type(gid=gid_type(data=gid_bytes(self.participant, self.distro))))
        finally:
            # cyclonedds has no public close: its finaliser deletes the participant and every entity in it.
            self.participant.__del__()
