"""The one switch point: a URL picks emulated or serial instruments (DESIGN.md, "One code path").

    with open_hardware("emulated://") as hw:              # in-process, one shared world
        hw.projector.load_sequence(seq)
    open_hardware("projector=/dev/pts/5,pattern_dmd=/dev/pts/6,detector=/dev/pts/7")
    open_hardware("socket://127.0.0.1:5000")               # ports 5000, 5001, 5002

A spec is one URL for all three instruments, or ``projector=URL,pattern_dmd=URL,detector=URL``.
URL forms:

    emulated://[?backend=opencl|numpy&seed=N&config=NAME]
                                                in-process EmulatedWorld (shared by all three),
                                                config a bench config preset or TOML path
    serial:///dev/ttyUSB0[?baud=115200]         a device path (the serial:// scheme stripped)
    /dev/pts/5, COM3                            a device path as it is
    socket://HOST:PORT, rfc2217://HOST:PORT,    any pyserial URL, passed to serial_for_url
    loop://, spy://..., hwgrep://..., alt://...
    alp://N[?version=4.2&lib=DIR&trigger=internal|in]
                                                a ViALUX ALP-4 board through alp4lib
                                                (projector or pattern_dmd; pip install
                                                'dmdbench[alp]'), controller/drivers/alp.py
    spcm:///dev/spcm0[?range_mv=500&rate_hz=N]  a Spectrum M4i through spcm (detector; pip
                                                install 'dmdbench[spcm]'),
                                                controller/drivers/spcm.py

Vendor instruments (alp://, spcm://) and emulated:// ones do not mix: an emulated detector
measures the emulated DMDs' light, which a real DMD never shows (docs/hardware.md).

A bench config (bench.config: the emulated bench's physics) can also be given as
``open_hardware(spec, config=cfg, seed=N)``; it must agree with the URL's when both are given.
Real instruments are their own physics: for them a config other than ``ideal`` is refused.

A single socket:// URL means three consecutive ports (projector, pattern_dmd, detector), as
``dmdbench serve --tcp PORT`` opens them. Every serial instrument must answer ``*IDN?`` as the
kind it is wired as, with the protocol version of contracts.protocol.spec.PROTOCOL_VERSION.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from urllib.parse import parse_qsl, urlsplit

import serial as _pyserial

from dmdbench.bench.instruments.emulated import (
    EmulatedDetector,
    EmulatedPatternDMD,
    EmulatedProjector,
)
from dmdbench.bench.instruments.world import EmulatedWorld, Faults
from dmdbench.contracts.ports import Detector, HardwareError, PatternDMD, Projector
from dmdbench.contracts.protocol.client import DeviceTimeout, identity_kind, protocol_version
from dmdbench.contracts.protocol.spec import KINDS, PROTOCOL_VERSION

DEFAULT_TIMEOUT_S = 1.0
DEFAULT_BAUD = 115200
PYSERIAL_SCHEMES = ("socket", "rfc2217", "loop", "spy", "hwgrep", "alt", "cp2110")
ALLOWED_FORMS = ("emulated://[?backend=opencl|numpy&seed=N&config=NAME], "
                 "serial:///dev/ttyX[?baud=N], "
                 "a device path (/dev/pts/5, COM3), socket://HOST:PORT, rfc2217://HOST:PORT, "
                 "loop://, spy://..., alp://N, spcm:///dev/spcm0; "
                 "or projector=URL,pattern_dmd=URL,detector=URL")
VENDOR_SCHEMES = ("alp", "spcm")

__all__ = ["DeviceTimeout", "EmulatedWorld", "Faults", "Hardware", "HardwareError",
           "open_hardware", "open_port", "parse_hardware_spec"]


@dataclass
class Hardware:
    """The three instruments (each a subclass of its port in contracts.ports), the URL each
    was opened from, and the EmulatedWorld behind the emulated ones (None for serial
    instruments; set its ``faults`` to inject faults)."""

    projector: Projector
    pattern_dmd: PatternDMD
    detector: Detector
    urls: dict = field(default_factory=dict)
    world: EmulatedWorld | None = None

    def devices(self) -> dict:
        return {"projector": self.projector, "pattern_dmd": self.pattern_dmd,
                "detector": self.detector}

    def close(self) -> None:
        for device in self.devices().values():
            device.close()

    def __enter__(self) -> Hardware:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _spec_error(part: str, why: str) -> ValueError:
    return ValueError(f"hardware spec {part!r}: {why}; allowed: {ALLOWED_FORMS}")


def parse_hardware_spec(spec: str) -> dict[str, str]:
    """{kind: URL} for the three instruments; ValueError naming the bad part otherwise."""
    spec = (spec or "emulated://").strip()
    if not spec.startswith(tuple(f"{k}=" for k in KINDS)):
        check_url(spec, spec)
        if spec.startswith("socket://"):
            return _consecutive_sockets(spec)
        if not spec.startswith("emulated://"):
            raise _spec_error(spec, "one serial URL cannot be three instruments: name each "
                                    "with projector=URL,pattern_dmd=URL,detector=URL")
        return dict.fromkeys(KINDS, spec)
    urls = {}
    for part in spec.split(","):
        kind, sep, url = part.strip().partition("=")
        if not sep or kind not in KINDS:
            raise _spec_error(part, f"each part is KIND=URL with KIND one of {', '.join(KINDS)}")
        if kind in urls:
            raise _spec_error(part, f"{kind} given twice")
        urls[kind] = check_url(url.strip(), part)
    missing = [k for k in KINDS if k not in urls]
    if missing:
        raise _spec_error(spec, f"missing {', '.join(missing)}")
    _check_vendor_mix(urls, spec)
    return urls


def _vendor(url: str) -> bool:
    return url.partition("://")[0] in VENDOR_SCHEMES


def _check_vendor_mix(urls: dict, spec: str) -> None:
    """Each vendor URL names an instrument of its kind, one board per DMD, and none is mixed
    with emulated:// instruments."""
    vendor = {k: u for k, u in urls.items() if _vendor(u)}
    for kind, url in vendor.items():
        want = ("projector", "pattern_dmd") if url.startswith("alp://") else ("detector",)
        if kind not in want:
            what = ("an ALP board is a DMD" if url.startswith("alp")
                    else "a Spectrum card is a detector")
            raise _spec_error(f"{kind}={url}", f"{what}: give it as {' or '.join(want)}")
    alp = [u.partition("?")[0] for u in vendor.values() if u.startswith("alp://")]
    named = [u for u in alp if u != "alp://0"]  # alp://0 (ALP_DEFAULT): the next free board
    if len(named) != len(set(named)):
        raise _spec_error(spec, "one ALP board cannot be both DMDs: give each its own serial "
                                "number (alp://SERIAL), or alp://0 for the next free board")
    emulated = [k for k, u in urls.items() if u.startswith("emulated://")]
    if vendor and emulated:
        raise _spec_error(spec, f"{', '.join(emulated)} emulated with {', '.join(vendor)} real: "
                                "an emulated detector measures the emulated DMDs' light, which "
                                "a real DMD never shows (and a real detector sees no emulated "
                                "DMD): make all three real, or all emulated://")


def check_url(url: str, part: str) -> str:
    """``url`` if it has an allowed form, else ValueError naming ``part``."""
    if not url:
        raise _spec_error(part, "empty URL")
    scheme, sep, rest = url.partition("://")
    if not sep:
        if url.startswith("/") or url.upper().startswith("COM"):
            return url
        raise _spec_error(part, "not a URL or a device path")
    if scheme == "emulated":
        _emulated_options(url, part)
    elif scheme in VENDOR_SCHEMES:
        _vendor_options(url, part)
    elif scheme == "serial":
        _serial_path(url, part)
    elif scheme not in PYSERIAL_SCHEMES:
        raise _spec_error(part, f"unknown scheme {scheme!r}")
    elif scheme in ("socket", "rfc2217"):
        _host_port(url, part)
    return url


def _vendor_options(url: str, part: str) -> dict:
    from dmdbench.controller.drivers.alp import parse_alp_url
    from dmdbench.controller.drivers.spcm import parse_spcm_url

    try:
        return (parse_alp_url if url.startswith("alp://") else parse_spcm_url)(url)
    except ValueError as exc:
        raise _spec_error(part, str(exc)) from None


URL_OPTIONS = {"socket": {"logging": ("debug", "info", "warning", "error")},
               "rfc2217": {"logging": ("debug", "info", "warning", "error"),
                           "ign_set_control": None, "poll_modem": None, "timeout": "number"}}
"""The ?options pyserial's socket:// and rfc2217:// take (values; None: no value needed)."""


def _host_port(url: str, part: str) -> tuple[str, int]:
    """(host, port) of a socket:// or rfc2217:// URL, its options checked: the host may be
    a name, an IPv4 address or an IPv6 literal in brackets ([::1]), the port 1..65535."""
    try:
        split = urlsplit(url)
        host, port = split.hostname, split.port
    except ValueError as exc:
        raise _spec_error(part, f"bad HOST:PORT ({exc}; an IPv6 address goes in brackets, "
                                "socket://[::1]:5000)") from None
    if not host or port is None:
        raise _spec_error(part, "needs HOST:PORT (an IPv6 address in brackets: [::1]:5000)")
    if not 1 <= port <= 65535:
        raise _spec_error(part, f"port {port} is outside 1..65535")
    if split.path not in ("", "/") or split.fragment:
        raise _spec_error(part, f"nothing may follow HOST:PORT but ?options, got "
                                f"{split.path!r}")
    _url_options(split.scheme, split.query, part)
    return host, port


def _url_options(scheme: str, query: str, part: str) -> None:
    """Each ?option one that pyserial takes for ``scheme``, with a value it takes (pyserial's
    own refusal reads "'debug|info|warning|error'")."""
    allowed = URL_OPTIONS.get(scheme, {})
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key not in allowed:
            names = ", ".join(allowed) or "none"
            raise _spec_error(part, f"unknown option {key!r} for {scheme}:// (options: {names})")
        values = allowed[key]
        if values == "number":
            try:
                ok = float(value) > 0
            except ValueError:
                ok = False
        else:
            ok = values is None or value in values
        if not ok:
            want = "a number > 0" if values == "number" else " | ".join(values or ())
            raise _spec_error(part, f"option {key}={value!r}: must be {want}")


def _netloc(host: str, port: int) -> str:
    """HOST:PORT for a URL, an IPv6 literal in brackets."""
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


def _consecutive_sockets(url: str) -> dict[str, str]:
    host, port = _host_port(url, url)
    if port + len(KINDS) - 1 > 65535:
        raise _spec_error(url, "port + 2 must be <= 65535")
    query = urlsplit(url).query
    tail = f"?{query}" if query else ""
    return {kind: f"socket://{_netloc(host, port + i)}{tail}" for i, kind in enumerate(KINDS)}


def _emulated_options(url: str, part: str) -> dict:
    split = urlsplit(url)
    if split.netloc or split.path not in ("", "/"):
        raise _spec_error(part, "emulated:// takes only ?backend=...&seed=...&config=...")
    options = {}
    for key, value in parse_qsl(split.query, keep_blank_values=True):
        if key == "backend" and value in ("opencl", "numpy"):
            options["backend"] = value
        elif key == "seed" and value.isdigit():
            options["seed"] = int(value)
        elif key == "config" and value:
            options["config"] = value
        else:
            raise _spec_error(part, f"bad option {key}={value!r} (backend=opencl|numpy, "
                                    "seed=N, config=NAME_OR_FILE)")
    return options


def _serial_path(url: str, part: str) -> tuple[str, dict]:
    """(device path, serial_for_url keyword options) of a serial:// URL."""
    path, _, query = url[len("serial://"):].partition("?")
    if not path:
        raise _spec_error(part, "serial:// needs a device path, e.g. serial:///dev/ttyUSB0")
    options = {}
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key == "baud" and value.isdigit() and int(value) > 0:
            options["baudrate"] = int(value)
        else:
            raise _spec_error(part, f"bad option {key}={value!r} (baud=N)")
    return path, options


def open_port(url: str, timeout_s: float = DEFAULT_TIMEOUT_S):
    """A pyserial port for a serial URL: ``timeout`` and ``write_timeout`` set, raw bytes."""
    options = {"baudrate": DEFAULT_BAUD}
    target = url
    if url.startswith("serial://"):
        target, extra = _serial_path(url, url)
        options.update(extra)
    if "://" not in target:  # a device path: one host at a time (flock, pyserial's own)
        options["exclusive"] = True
    return _pyserial.serial_for_url(target, timeout=timeout_s, write_timeout=timeout_s,
                                    **options)


def open_hardware(spec: str = "emulated://", *, timeout_s: float = DEFAULT_TIMEOUT_S,
                  retries: int = 2, world: EmulatedWorld | None = None,
                  slow_timeout_s: float | None = None, config=None,
                  seed: int | None = None) -> Hardware:
    """Open the three instruments of ``spec`` (see the module docstring).

    ``timeout_s``: seconds of silence before a serial read gives up (and the write timeout);
    ``retries``: repeats of idempotent queries; ``world``: the EmulatedWorld for emulated://
    (made from the URL's options, ``config`` and ``seed`` when None); ``slow_timeout_s``: for
    INIT and ARM. ``config`` (a BenchConfig, bench.config.load_config) and
    ``seed`` are the emulated bench's; ValueError for a config other than ``ideal`` on real
    instruments, or where they contradict the URL's options or ``world``.
    """
    urls = parse_hardware_spec(spec)
    require_vendor_libraries(urls)
    devices, opened = {}, []
    if not _any_emulated(urls):
        refuse_config_for_real_instruments(config, spec)
    elif world is not None:
        _check_world(world, config, seed)
    else:
        world = _world_for(urls, config, seed)
    try:
        for kind, url in urls.items():
            if url.startswith("emulated://"):
                device = _emulated(kind, world, url)
            elif _vendor(url):
                device = _vendor_device(kind, url)
            else:
                device = _serial(kind, url, timeout_s, retries, slow_timeout_s)
            opened.append(device)
            devices[kind] = device
    except BaseException:
        for device in opened:
            device.close()
        raise
    return Hardware(urls=urls, world=world if _any_emulated(urls) else None, **devices)


def _any_emulated(urls: dict) -> bool:
    return any(u.startswith("emulated://") for u in urls.values())


def refuse_config_for_real_instruments(config, spec) -> None:
    """ValueError unless ``config`` is None or ``ideal``: a bench config is the emulated
    bench's physics, and real instruments are what they are."""
    from dmdbench.bench.config import given_config

    config = given_config(config)
    if config is None or config.is_ideal:
        return
    raise ValueError(f"a bench config ({config.name}) describes the emulated bench's physics; "
                     f"--hardware {spec} is real instruments: drop --config (or use "
                     "--config ideal)")


def _world_for(urls: dict, config=None, seed: int | None = None) -> EmulatedWorld:
    options = {_emulated_key(u): u for u in urls.values() if u.startswith("emulated://")}
    if len(options) > 1:
        raise _spec_error(",".join(urls.values()), "emulated instruments share one world: give "
                                                   "them the same options")
    url = next(iter(options.values()))
    opts = _emulated_options(url, url)
    if "config" in opts or config is not None:
        opts["config"] = _emulated_config(opts.get("config"), config, url)
    if seed is not None:
        if "seed" in opts and opts["seed"] != int(seed):
            raise _spec_error(url, f"seed={opts['seed']} in the URL but seed {seed} given")
        opts["seed"] = int(seed)
    return EmulatedWorld(**opts)


def _emulated_config(in_url: str | None, given, url: str):
    """The BenchConfig of the emulated world: the one ``given`` (a BenchConfig), or the one the
    URL names (``config=NAME_OR_FILE``, read here, once); ValueError when they differ."""
    from dmdbench.bench.config import given_config, load_config

    given = given_config(given)
    named = None if in_url is None else load_config(in_url)
    if given is not None and named is not None and named != given:
        raise _spec_error(url, f"config={in_url} in the URL but config {given.name} given")
    return given if given is not None else named


def _check_world(world: EmulatedWorld, config, seed) -> None:
    """A given world must already be what ``config`` and ``seed`` ask for."""
    from dmdbench.bench.config import given_config

    if config is not None and given_config(config) != world.config:
        raise ValueError(f"open_hardware: the world given has bench config "
                         f"{world.config.name!r}, not {getattr(config, 'name', config)!r}")
    if seed is not None and int(seed) != world.seed:
        raise ValueError(f"open_hardware: the world given has seed {world.seed}, not {seed}")


def _emulated_key(url: str) -> tuple:
    return tuple(sorted(_emulated_options(url, url).items()))


_EMULATED = {"projector": EmulatedProjector, "pattern_dmd": EmulatedPatternDMD,
             "detector": EmulatedDetector}


def _emulated(kind: str, world: EmulatedWorld, url: str):
    return _EMULATED[kind](world, url)


def require_vendor_libraries(urls: dict) -> None:
    """Before anything is opened: every vendor package the spec needs is importable, or one
    MissingDriverLibrary naming each missing one and how to install it."""
    from dmdbench.controller.drivers.alp import import_alp4
    from dmdbench.controller.drivers.spcm import import_spcm
    from dmdbench.controller.drivers.vendor import MissingDriverLibrary

    missing = []
    for scheme, load in (("alp", import_alp4), ("spcm", import_spcm)):
        needed = [u for u in urls.values() if u.startswith(f"{scheme}://")]
        if needed:
            try:
                load(needed[0])
            except MissingDriverLibrary as exc:
                missing.append(str(exc))
    if missing:
        raise MissingDriverLibrary("; ".join(missing))


def _vendor_device(kind: str, url: str):
    """An alp:// or spcm:// driver; MissingDriverLibrary (an OSError: one line, exit 2 in the
    CLI) when the vendor's package or library is not installed."""
    if url.startswith("alp://"):
        from dmdbench.controller.drivers.alp import open_alp

        return open_alp(kind, url)
    from dmdbench.controller.drivers.spcm import open_spcm

    return open_spcm(kind, url)


def _serial(kind: str, url: str, timeout_s: float, retries: int, slow_timeout_s):
    from dmdbench.controller.drivers.serial import SerialDetector, SerialPatternDMD, SerialProjector

    classes = {"projector": SerialProjector, "pattern_dmd": SerialPatternDMD,
               "detector": SerialDetector}
    try:
        port = open_port(url, timeout_s)
    except (OSError, ValueError, _pyserial.SerialException) as exc:
        raise HardwareError(kind, "open", f"cannot open {url}: {exc}") from exc
    except KeyError:  # pyserial's own message about a URL it cannot parse fails to format
        raise HardwareError(kind, "open", f"cannot open {url}: pyserial cannot parse it; "
                                          f"allowed: {ALLOWED_FORMS}") from None
    options = {"url": url, "retries": retries}
    if slow_timeout_s is not None:
        options["slow_timeout_s"] = slow_timeout_s
    device = classes[kind](port, **options)
    try:
        device.synchronise()  # take the instrument as found: line noise, a dead host
        _check_identity(kind, url, device)
        device.take_over()  # left playing, left configured: ABOR, *RST
    except BaseException:
        device.close()
        raise
    return device


def _check_identity(kind: str, url: str, device) -> None:
    """The instrument on ``url`` must say it is a ``kind`` speaking our protocol version."""
    identity = device.identify()
    claimed = identity_kind(identity)
    if claimed != kind:
        raise HardwareError(kind, "*IDN?", f"{url} answered as {claimed!r} ({identity}); "
                                           f"expected a {kind}: check which URL goes to which "
                                           "instrument")
    version = protocol_version(identity)
    if version != PROTOCOL_VERSION:
        raise HardwareError(kind, "*IDN?", f"{url} speaks protocol {version}, this dmdbench "
                                           f"speaks {PROTOCOL_VERSION} ({identity})")
