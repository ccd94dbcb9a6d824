"""Opening the links of paired modules for `track` and `record`: one
`patterntrack.links.ModuleHost` per link, the host path the demo uses too."""

from __future__ import annotations

from . import pairing_store as store
from .cli import CommandError
from .module_link import LinkError, module_hex, open_link, parse_module_id


def paired_records(ids: list[str] | None) -> list[dict]:
    try:
        if ids:
            return [store.load(module_hex(parse_module_id(i))) for i in ids]
        recs = store.list_records()
    except (store.PairingStoreError, LinkError) as e:
        raise CommandError(str(e)) from e
    if not recs:
        raise CommandError(
            "no modules are paired: pair one with `patterntrack pair --phone MODEL ...` "
            "(or replay a recording with `patterntrack replay`)"
        )
    return recs


def open_sources(recs: list[dict], link_override: str | None = None) -> list:
    """One ModuleHost per distinct link, with every module's key and counter file; read
    its dot frames with session.live_dots."""
    from patterntrack import links

    by_link: dict[str, list[dict]] = {}
    for r in recs:
        by_link.setdefault(link_override or r["link"], []).append(r)
    sources = []
    try:
        for spec, rs in by_link.items():
            keys = {int(r["module_id"], 16): bytes.fromhex(r["key"]) for r in rs}
            link = open_link(spec, paired=set(keys))
            counters = {int(r["module_id"], 16): store.counter_path(r["module_id"]) for r in rs}
            sources.append(links.ModuleHost(link.inner, keys, counters, modules=set(keys)))
    except LinkError as e:
        for s in sources:
            s.link.close()
        raise CommandError(str(e)) from e
    return sources
