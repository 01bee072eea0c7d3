"""One registry per kind (planners, predictors), open to plugins.

A name resolves, in order, to what was registered in this process (simcrowd's own and
``register_planner`` / ``register_predictor``), to an installed package's entry point (groups
``simcrowd.planners`` and ``simcrowd.predictors``, read lazily, the first time a name is not found,
so start-up reads no package metadata), or, for ``package.module:attribute``, to that attribute,
imported. Every refusal is one :class:`~simcrowd.core.errors.SimCrowdError` line naming what was given
and what was expected; an unknown name suggests the closest of every registered one.

A plugin's identity (where it came from) and a digest of its code (:meth:`Plugin.code_digest`) enter
its episodes' keys, so editing a plugin reruns its episodes, as editing simcrowd does.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import inspect
import os
import re
import sys
import threading
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from simcrowd.core.errors import ConfigError, UnknownNameError
from simcrowd.core.options import Option, declared

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]*")
# module:attribute, both dotted Python names (the form entry points use).
_TARGET = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")


class PluginWarning(UserWarning):
    """An installed entry point that could not be loaded (the others still are)."""


@dataclass
class Plugin:
    """A registered factory and the options it takes (type and range beside each, as simcrowd's
    own are declared: :mod:`simcrowd.core.options`). ``origin``: "builtin", "registered" (in this
    process), "entry point" or "module:attr"; ``identity`` says where it came from in words."""

    name: str
    factory: Callable[..., Any]
    options: dict[str, Option]
    origin: str
    identity: str
    kind: str = "planner"
    module: str = ""  # the module it was found in (module:attr's, an entry point's): digested too
    _digest: str | None = field(default=None, repr=False, compare=False)

    @property
    def builtin(self) -> bool:
        return self.origin == "builtin"

    def code_digest(self) -> str:
        """sha256 (16 hex digits) of the plugin's code as it is on disk: every ``.py`` file of the
        top-level package that defines its factory, and of the one it was found in (one module's
        file where it is no package; the factory's source where it has no file), and the factory's
        ``simcrowd_digest`` where it has one (a learned policy's weights,
        :mod:`simcrowd.tooling.gym.policy`)."""
        if self._digest is None:
            h = hashlib.sha256()
            modules = dict.fromkeys(m for m in (getattr(self.factory, "__module__", ""), self.module) if m)
            for name in modules:
                h.update(_module_digest(name, self.factory).encode())
            extra = getattr(self.factory, "simcrowd_digest", None)
            if extra:
                h.update(b"simcrowd_digest\0" + str(extra).encode())
            self._digest = h.hexdigest()[:16]
        return self._digest

    def key(self) -> str | None:
        """What an episode's key holds of this plugin: None for simcrowd's own (simcrowd's code
        version covers them), else its identity and code digest."""
        return None if self.builtin else f"{self.identity} sha256:{self.code_digest()}"


def _module_digest(name: str, factory: Callable[..., Any]) -> str:
    h = hashlib.sha256()
    module = sys.modules.get(name)
    top = sys.modules.get(module.__name__.split(".")[0]) if module is not None else None
    roots = [Path(p) for p in getattr(top, "__path__", ())] if top is not None else []
    files: list[Path] = []
    for root in roots:
        files += sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
    if not files and module is not None and getattr(module, "__file__", None):
        files = [Path(str(module.__file__))]
    if files:
        for p in files:
            h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    else:  # defined in a notebook or `python -c`: its own source, where inspect finds it
        try:
            h.update(inspect.getsource(factory).encode())
        except (OSError, TypeError):
            h.update(getattr(factory, "__qualname__", repr(factory)).encode())
    return h.hexdigest()


def _describe(obj: object) -> str:
    return f"{type(obj).__name__} {obj!r}"[:80]


def load_target(target: str, kind: str) -> Any:
    """The attribute ``module:attr`` names, imported from the environment or, failing that, the
    current folder (a ``my_planner.py`` beside the command); a module that fails to import is one
    line naming it and its error."""
    module_name, _, attr = target.partition(":")
    here = os.getcwd()
    if here not in sys.path:  # appended: an installed module of the same name wins
        sys.path.append(here)
    try:
        obj: Any = importlib.import_module(module_name)
    except Exception as e:  # its own bug as much as a missing module: one line either way
        raise ConfigError(
            f"{kind} {target!r}: cannot import module {module_name!r} ({type(e).__name__}: {e})"
        ) from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ConfigError(
                f"{kind} {target!r}: module {module_name!r} has no attribute {attr!r}"
            ) from None
    return obj


class Registry:
    """The names of one kind of plugin. ``call_with``: the keywords the factory is always called
    with (a planner's ``robot`` and ``control_dt_s``), checked against its signature at
    registration; ``reserved``: keys no plugin may declare as an option (they mean something else
    to simcrowd); ``extra``: names that resolve elsewhere (the oracle predictor), never registered."""

    def __init__(
        self,
        kind: str,
        group: str,
        *,
        call_with: tuple[str, ...] = (),
        reserved: tuple[str, ...] = ("name",),
        extra: tuple[str, ...] = (),
    ) -> None:
        self.kind, self.group = kind, group
        self.call_with, self.reserved, self.extra = call_with, reserved, extra
        self._plugins: dict[str, Plugin] = {}
        self._entry_points_read = False
        self._lock = threading.RLock()
        self.load_errors: list[str] = []  # one line per entry point that raised on load

    # -- registering ----------------------------------------------------------------------------

    def register(
        self,
        name: str,
        factory: Callable[..., Any],
        *,
        options: Mapping[str, Option] | type | None = None,
        replace: bool = False,
        origin: str = "registered",
        identity: str | None = None,
    ) -> Plugin:
        """Register ``factory`` under ``name``. ``options``: a mapping of :class:`Option`, or a
        dataclass whose fields declare them (default: the factory's own, when it is such a
        dataclass). A name registered before is refused unless ``replace``."""
        where = f"register_{self.kind}({name!r})"
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            raise ConfigError(
                f"register_{self.kind}: name: expected letters, digits and - _ . + (no ':' or spaces), "
                f"found {name!r}"
            )
        plugin = self._plugin(name, factory, options, origin, identity or self._identity(factory), where)
        with self._lock:
            if name in self.extra or (name in self._plugins and not replace):
                was = "simcrowd's own" if name in self.extra else self._plugins[name].identity
                raise ConfigError(
                    f"{where}: the name is already registered ({was}); pass replace=True to replace it"
                )
            self._plugins[name] = plugin
        return plugin

    def _identity(self, factory: Callable[..., Any]) -> str:
        return f"{getattr(factory, '__module__', '?')}:{getattr(factory, '__qualname__', repr(factory))}"

    def _plugin(
        self,
        name: str,
        factory: object,
        options: Mapping[str, Option] | type | None,
        origin: str,
        identity: str,
        where: str,
    ) -> Plugin:
        if not callable(factory):
            raise ConfigError(
                f"{where}: expected a {self.kind} factory (a class or function returning a {self.kind}), "
                f"found {_describe(factory)}"
            )
        try:
            sig: inspect.Signature | None = inspect.signature(factory)
        except (TypeError, ValueError):  # a builtin without a signature: trusted as it is
            sig = None
        if sig is not None and self.call_with:
            try:
                sig.bind_partial(**dict.fromkeys(self.call_with))
            except TypeError:
                takes = ", ".join(f"{k}=" for k in self.call_with)
                raise ConfigError(
                    f"{where}: expected a {self.kind} factory taking {takes}, found "
                    f"{getattr(factory, '__qualname__', factory)!r} with signature {sig}"
                ) from None
        if options is None:
            own = isinstance(factory, type) and dataclasses.is_dataclass(factory)
            options = declared(factory) if own and isinstance(factory, type) else {}
        elif isinstance(options, type):
            if not dataclasses.is_dataclass(options):
                raise ConfigError(
                    f"{where}: options: expected a mapping of Option or a dataclass declaring them, "
                    f"found {options.__name__}"
                )
            options = declared(options)
        opts = dict(options)
        for key, opt in opts.items():
            if not isinstance(opt, Option):
                raise ConfigError(
                    f"{where}: options: {key!r}: expected a simcrowd.core.options.Option, "
                    f"found {_describe(opt)}"
                )
        clash = sorted(set(opts) & {*self.reserved, *self.call_with})
        if clash:
            raise ConfigError(
                f"{where}: options: {', '.join(map(repr, clash))} reserved by simcrowd "
                f"({', '.join(sorted({*self.reserved, *self.call_with}))}); rename the option"
            )
        module = identity.partition(":")[0] if origin in ("module:attr", "entry point") else ""
        return Plugin(name, factory, opts, origin, identity, self.kind, module)

    # -- looking up -----------------------------------------------------------------------------

    def get(self, name: object, also: tuple[str, ...] = ()) -> Plugin:
        """The plugin ``name`` names: registered, an installed entry point, or ``module:attr``;
        ``also``: names valid where it is asked (the oracle), listed in an unknown name's hint."""
        if not isinstance(name, str):
            raise UnknownNameError(self.kind, name, (*self.names(), *also))
        with self._lock:
            found = self._plugins.get(name)
            if found is not None:
                return found
            if ":" in name:
                return self._target(name)
            self._read_entry_points()
            found = self._plugins.get(name)
        if found is None:
            raise UnknownNameError(self.kind, name, (*self.names(), *also))
        return found

    def _target(self, name: str) -> Plugin:
        if not _TARGET.fullmatch(name):
            raise ConfigError(f"{self.kind} {name!r}: expected a registered name or package.module:attribute")
        obj = load_target(name, self.kind)
        options = getattr(obj, "simcrowd_options", None)
        plugin = self._plugin(name, obj, options, "module:attr", name, f"{self.kind} {name!r}")
        self._plugins[name] = plugin
        return plugin

    def _read_entry_points(self) -> None:
        if self._entry_points_read:
            return
        self._entry_points_read = True
        from importlib.metadata import entry_points

        for ep in entry_points(group=self.group):
            dist = getattr(ep.dist, "name", None) or "an unknown package"
            known = self._plugins.get(ep.name)
            if known is not None:  # registered here first, or a second package's same name
                if known.origin != "entry point" or ep.value not in known.identity:
                    line = (
                        f"{self.kind} entry point {ep.name!r} of package {dist} ({ep.value}) left out: "
                        f"the name is already {known.identity}"
                    )
                    if line not in self.load_errors:
                        self.load_errors.append(line)
                        warnings.warn(line, PluginWarning, stacklevel=3)
                continue
            try:
                obj = ep.load()
                plugin = self._plugin(
                    ep.name, obj, getattr(obj, "simcrowd_options", None), "entry point",
                    f"{ep.value} (entry point of {dist})", f"entry point {ep.name!r} of {dist}",
                )  # fmt: skip
            except Exception as e:  # one broken package must not hide the others
                line = (
                    f"{self.kind} entry point {ep.name!r} of package {dist} failed to load "
                    f"({type(e).__name__}: {e}); its other plugins and every other package's still load"
                )
                self.load_errors.append(line)
                warnings.warn(line, PluginWarning, stacklevel=3)
                continue
            self._plugins[ep.name] = plugin

    def rescan(self) -> None:
        """Read the installed entry points again (a package installed after the first lookup, in a
        long-lived process such as a notebook); names already known are kept."""
        with self._lock:
            self._entry_points_read = False
            self._read_entry_points()

    def unregister(self, name: str) -> None:
        """Forget a plugin (never one of simcrowd's own); a later lookup may find it installed again."""
        with self._lock:
            plugin = self._plugins.get(name)
            if plugin is None or plugin.builtin:
                raise UnknownNameError(
                    f"{self.kind} plugin", name, [n for n, p in self._plugins.items() if not p.builtin]
                )
            del self._plugins[name]

    def names(self) -> list[str]:
        """Every name registered or installed (the entry points read), in registration order."""
        with self._lock:
            self._read_entry_points()
            return [n for n, p in self._plugins.items() if p.origin != "module:attr"]

    def __contains__(self, name: object) -> bool:
        try:
            self.get(name)
        except (UnknownNameError, ConfigError):
            return False
        return True

    def runtime(self) -> list[Plugin]:
        """The plugins registered in this process by ``register_*`` (not simcrowd's, not installed):
        what a fresh process (a Ray worker) cannot find on its own."""
        return [p for p in self._plugins.values() if p.origin == "registered"]

    def adopt(self, plugins: list[Plugin]) -> None:
        """Register another process's runtime plugins here (a Ray worker), replacing none of ours."""
        with self._lock:
            for p in plugins:
                self._plugins.setdefault(p.name, p)

    def mapping(self) -> RegistryView:
        return RegistryView(self, lambda p: p.factory)

    def options_mapping(self) -> RegistryView:
        return RegistryView(self, lambda p: p.options)


class RegistryView(Mapping[str, Any]):
    """A read-only mapping over a registry's names (``PLANNERS``, ``PREDICTORS``): iterating it reads
    the installed entry points; ``view['pkg.mod:attr']`` resolves that too."""

    def __init__(self, registry: Registry, value: Callable[[Plugin], Any]) -> None:
        self._registry, self._value = registry, value

    def __getitem__(self, name: str) -> Any:
        return self._value(self._registry.get(name))

    def __iter__(self) -> Iterator[str]:
        return iter(self._registry.names())

    def __len__(self) -> int:
        return len(self._registry.names())

    def __contains__(self, name: object) -> bool:
        return name in self._registry
