"""What an ELF program needs to run, read from its headers (no execution, any host).

`read_elf(data)` gives the machine (e_machine), whether the program asks for a
dynamic loader (PT_INTERP), and its DT_NEEDED libraries. The NEEDED names are found
the way the loader finds them: the PT_DYNAMIC segment's entries, with DT_STRTAB (a
virtual address) mapped to a file offset through the PT_LOAD segments. ELF32 and
ELF64, either byte order.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

EM_AARCH64 = 183
PT_LOAD, PT_DYNAMIC, PT_INTERP = 1, 2, 3
DT_NULL, DT_NEEDED, DT_STRTAB = 0, 1, 5


class ElfError(ValueError):
    pass


@dataclass
class ElfInfo:
    machine: int
    interpreter: str | None  # dynamic loader path; None for a static program
    needed: list[str] = field(default_factory=list)

    def needs(self, prefix: str) -> list[str]:
        """NEEDED libraries whose name starts with `prefix` (e.g. "libcamera.so")."""
        return [n for n in self.needed if n.startswith(prefix)]


def read_elf(data: bytes) -> ElfInfo:
    if len(data) < 52 or data[:4] != b"\x7fELF":
        raise ElfError("not an ELF file")
    is64 = data[4] == 2
    end = "<" if data[5] == 1 else ">"
    try:
        if is64:
            (machine,) = struct.unpack_from(end + "H", data, 18)
            (phoff,) = struct.unpack_from(end + "Q", data, 32)
            phentsize, phnum = struct.unpack_from(end + "HH", data, 54)
            ph_fmt = end + "IIQQQQQQ"  # type, flags, offset, vaddr, paddr, filesz, memsz, align
        else:
            (machine,) = struct.unpack_from(end + "H", data, 18)
            (phoff,) = struct.unpack_from(end + "I", data, 28)
            phentsize, phnum = struct.unpack_from(end + "HH", data, 42)
            ph_fmt = end + "IIIIIIII"  # type, offset, vaddr, paddr, filesz, memsz, flags, align
        segs = []
        for i in range(phnum):
            f = struct.unpack_from(ph_fmt, data, phoff + i * phentsize)
            if is64:
                p_type, _, off, vaddr, _, filesz, _, _ = f
            else:
                p_type, off, vaddr, _, filesz, _, _, _ = f
            segs.append((p_type, off, vaddr, filesz))
        interp = None
        for p_type, off, _, filesz in segs:
            if p_type == PT_INTERP:
                interp = data[off : off + filesz].split(b"\0", 1)[0].decode(errors="replace")
        needed_offsets, strtab_vaddr = [], None
        dyn_fmt, dyn_size = (end + "qQ", 16) if is64 else (end + "iI", 8)
        for p_type, off, _, filesz in segs:
            if p_type != PT_DYNAMIC:
                continue
            for pos in range(off, off + filesz - dyn_size + 1, dyn_size):
                tag, val = struct.unpack_from(dyn_fmt, data, pos)
                if tag == DT_NULL:
                    break
                if tag == DT_NEEDED:
                    needed_offsets.append(val)
                elif tag == DT_STRTAB:
                    strtab_vaddr = val
    except struct.error:
        raise ElfError("truncated ELF headers") from None
    needed = []
    if needed_offsets:
        if strtab_vaddr is None:
            raise ElfError("dynamic section without a string table")
        strtab = None
        for p_type, off, vaddr, filesz in segs:
            if p_type == PT_LOAD and vaddr <= strtab_vaddr < vaddr + filesz:
                strtab = off + (strtab_vaddr - vaddr)
        if strtab is None:
            raise ElfError("the dynamic string table is outside the file's loaded segments")
        for o in needed_offsets:
            start = strtab + o
            stop = data.find(b"\0", start)
            if stop < 0:
                raise ElfError("unterminated library name")
            needed.append(data[start:stop].decode(errors="replace"))
    return ElfInfo(machine, interp, needed)
