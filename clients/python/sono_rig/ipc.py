"""A namespace's iceoryx2 node and services, opened as the Rust processes open them
(``ipc-types/transport``): the file prefix ``sono_<namespace>_``, service names
``<namespace>/<topic>``, the topics' QoS, and no rights for other users on the namespace's
shared-memory files."""

import os
import re
import stat

import iceoryx2 as iox2

from ._wire import TOPICS

_NAMESPACE = re.compile(r"^[a-z0-9][a-z0-9_-]{0,31}$")
SHM_DIR = "/dev/shm"


class IpcError(Exception):
    """A namespace, node or service that cannot be opened, and why."""


def check_namespace(namespace: str) -> str:
    """The namespace, or :class:`IpcError` naming the rule it breaks (as ``Namespace::new``)."""
    if not _NAMESPACE.match(namespace):
        raise IpcError(
            f"namespace {namespace!r} must be 1..=32 characters of a-z, 0-9, '_' or '-', "
            "starting with a letter or digit"
        )
    return namespace


def restrict_namespace_files(namespace: str) -> None:
    """Takes the other users' rights off this user's files of the namespace in /dev/shm
    (iceoryx2 creates some with access for everyone) and refuses a file of another user that
    anyone may write, as ``sono_ipc::access`` does."""
    prefix = f"sono_{namespace}_"
    euid = os.geteuid()
    try:
        names = os.listdir(SHM_DIR)
    except OSError:
        return
    for name in names:
        if not name.startswith(prefix):
            continue
        path = os.path.join(SHM_DIR, name)
        try:
            st = os.lstat(path)
        except OSError:
            continue  # gone meanwhile
        if not stat.S_ISREG(st.st_mode):
            continue
        if st.st_uid == euid:
            if st.st_mode & 0o007:
                try:
                    os.chmod(path, stat.S_IMODE(st.st_mode) & ~0o007)
                except OSError:
                    pass
        elif st.st_mode & 0o002:
            raise IpcError(
                f"refusing namespace {namespace}: {path} belongs to uid {st.st_uid} and can be "
                "written by any local user"
            )


class Namespace:
    """One process's iceoryx2 node in a namespace; open services through it."""

    def __init__(self, namespace: str, node_name: str, root_dir: str | None = None):
        self.name = check_namespace(namespace)
        restrict_namespace_files(self.name)
        config = iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(f"sono_{self.name}_")
        if root_dir is not None:
            config.global_cfg.root_path = iox2.Path.new(root_dir if root_dir.endswith("/") else root_dir + "/")
        try:
            self.node = (
                iox2.NodeBuilder.new()
                .name(iox2.NodeName.new(node_name))
                .config(config)
                # Python's own signal handling stays in charge (SIGTERM, Ctrl-C).
                .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
                .create(iox2.ServiceType.Ipc)
            )
        except Exception as e:  # the bindings raise their own exception types
            raise IpcError(f"node {node_name!r} in namespace {self.name}: {e!r}") from e
        restrict_namespace_files(self.name)

    def publish_subscribe(self, topic: str, message_type):
        """The publish-subscribe service of ``topic`` (a key of ``messages.TOPICS``)."""
        qos = TOPICS[topic].qos
        service = f"{self.name}/{topic}"
        try:
            return (
                self.node.service_builder(iox2.ServiceName.new(service))
                .publish_subscribe(message_type)
                .max_publishers(qos["max_publishers"])
                .max_subscribers(qos["max_subscribers"])
                .subscriber_max_buffer_size(qos["subscriber_max_buffer_size"])
                .history_size(qos["history_size"])
                .subscriber_max_borrowed_samples(2)
                .max_nodes(qos["max_nodes"])
                .enable_safe_overflow(True)
                .open_or_create()
            )
        except Exception as e:
            raise IpcError(f"service {service}: {e!r}") from e

    def event(self, topic: str):
        """The event service that wakes the listeners of ``topic``'s subscribers
        (``<namespace>/<topic>/event``), as the Rust publishers notify it."""
        qos = TOPICS[topic].qos
        service = f"{self.name}/{topic}/event"
        try:
            return (
                self.node.service_builder(iox2.ServiceName.new(service))
                .event()
                .max_notifiers(qos["max_publishers"])
                .max_listeners(qos["max_subscribers"])
                .max_nodes(qos["max_nodes"])
                .open_or_create()
            )
        except Exception as e:
            raise IpcError(f"service {service}: {e!r}") from e
