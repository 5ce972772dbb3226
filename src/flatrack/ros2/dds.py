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
one Humble and Jazzy ship) can crash when both sides advertise it. Cyclone DDS's Python binding
11.0.1 gives every topic type information (it needs it to create the topic) and has no setting to
withhold it (``Compatibility/IgnoreTypeInformation`` filters what is *received*), so every reader
and writer here is created inside :func:`withhold_type_information`: the library copies a type's
information into an endpoint's discovery data only when the type has some (``ddsi_entity.c``).
``tests/test_ros2_xtypes.py`` and ``tests/test_ros2_loop.py`` read Cyclone DDS's discovery traces
to check that none is advertised.

Cyclone DDS reads its configuration from ``CYCLONEDDS_URI`` as usual (docs/ros2.md shows a
loopback-only one, the safe setting for tests).
"""

from __future__ import annotations

import contextlib
import ctypes
import struct
import threading
from dataclasses import dataclass

from flatrack.errors import FlatrackError
from flatrack.extras import require
from flatrack.ros2.messages import message_type
from flatrack.ros2.typehash import user_data_entry

__all__ = ["LOOPBACK_CONFIG", "ROS_TOPIC_PREFIX", "DISCOVERY_TOPIC", "DEFAULT_DEPTH", "Participant",
           "withhold_type_information", "gid_bytes", "take_valid"]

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


_TYPE_INFO_LOCK = threading.Lock()


def _type_information_size(topic) -> ctypes.c_uint32:
    """The ``uint32`` size of the serialised type information in ``topic``'s Cyclone DDS type.

    The Python binding's type (``ddspy_sertype_t``, cyclonedds-python 11.0.1 ``pysertype.c``) holds
    the serialised type information and type map as ``(pointer, uint32 size)`` pairs. The pair is
    found by its contents (both sizes, then the bytes behind the pointer), not by an offset.
    """
    info, mapping = topic.data_type.__idl__._xt_bytedata
    lib = require("cyclonedds.internal", feature="the ROS 2 node", extra="ros2").load_cyclonedds()
    sertype = ctypes.c_void_p()
    if lib.dds_get_entity_sertype(ctypes.c_int32(topic._ref), ctypes.byref(sertype)) != 0 or not sertype.value:
        raise FlatrackError("cannot reach the topic's type in Cyclone DDS (dds_get_entity_sertype failed)")
    base, span = sertype.value, 1024
    raw = ctypes.string_at(base, span)
    for offset in range(0, span - 32, 8):
        if struct.unpack_from("<I", raw, offset + 8)[0] != len(info):
            continue
        if struct.unpack_from("<I", raw, offset + 24)[0] != len(mapping):
            continue
        pointer, = struct.unpack_from("<Q", raw, offset)
        if pointer and ctypes.string_at(pointer, len(info)) == info:
            return ctypes.c_uint32.from_address(base + offset + 8)
    raise FlatrackError("cannot find the type information in Cyclone DDS's type: the installed cyclonedds is "
                        "not the one flatrack[ros2] pins (11.0.1)")


@contextlib.contextmanager
def withhold_type_information(topic):
    """Within the block, ``topic``'s type has no XTypes type information: endpoints created there advertise none.

    The library copies a type's information into an endpoint's discovery data when the endpoint
    is created (``ddsi_entity.c``), asking the type for it; a size of 0 means none. The size is set
    to 0 for the block and restored after it: the type (shared by every topic of that type in the
    process) needs the information again when another topic of it is created.

    Raises
    ------
    FlatrackError
        The type's layout is not the one described (another version of the binding).
    """
    with _TYPE_INFO_LOCK:
        size = _type_information_size(topic)
        saved, size.value = size.value, 0
        try:
            yield
        finally:
            size.value = saved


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

            self._topics[dds_name] = Topic(self.participant, dds_name, message_type(type_name, self.distro))
        return self._topics[dds_name]

    def _endpoint_qos(self, type_name: str, depth: int, transient_local: bool):
        p = self._policy
        durability = p.Durability.TransientLocal if transient_local else p.Durability.Volatile
        # rmw_cyclonedds_cpp blocks a reliable write without limit; a keep-last writer does not block on
        # its history, and 0.1 s bounds the rest (the node's exit command must not hang on a lost peer).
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

        topic = self._topic(dds_name, type_name)
        with withhold_type_information(topic):
            return DataWriter(self.participant, topic, qos=self._endpoint_qos(type_name, depth, transient_local))

    def publisher(self, topic: str, type_name: str, *, depth: int = DEFAULT_DEPTH):
        """A DDS writer of ROS 2 topic ``topic`` (``/cmd_vel``) with message type ``type_name``."""
        writer = self._writer(ROS_TOPIC_PREFIX + topic, type_name, depth=depth)
        self._endpoints.writers.append(writer)
        return writer

    def subscription(self, topic: str, type_name: str, *, depth: int = DEFAULT_DEPTH, listener=None):
        """A DDS reader of ROS 2 topic ``topic``; ``listener`` a ``cyclonedds.core.Listener``."""
        from cyclonedds.sub import DataReader  # noqa: PLC0415

        dds_topic = self._topic(ROS_TOPIC_PREFIX + topic, type_name)
        with withhold_type_information(dds_topic):
            reader = DataReader(self.participant, dds_topic, qos=self._endpoint_qos(type_name, depth, False),
                                listener=listener)
        self._endpoints.readers.append(reader)
        return reader

    def discovery_reader(self, listener=None):
        """A reader of ``ros_discovery_info`` (the nodes of the other participants)."""
        from cyclonedds.sub import DataReader  # noqa: PLC0415

        topic = self._topic(DISCOVERY_TOPIC, _DISCOVERY_TYPE)
        with withhold_type_information(topic):
            return DataReader(self.participant, topic, qos=self._endpoint_qos(_DISCOVERY_TYPE, 1, True),
                              listener=listener)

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
