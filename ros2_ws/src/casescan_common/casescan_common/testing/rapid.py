"""A reader of the RAPID modules casescan writes, for tests that parse an export back.

ROS-free. It reads the subset of ABB RAPID that a scan program uses: ``MODULE`` /
``ENDMODULE``, data declarations ``PERS|CONST|VAR <type> <name> := <aggregate>;`` and one or
more ``PROC`` bodies of instruction calls (``MoveJ``, ``MoveL``, ``SetDO``, ``ConfL`` ...),
with ``!`` comments. Aggregates are nested ``[...]`` lists of numbers, strings and booleans.
Anything else (an unterminated statement, a bracket that does not close, a ``PROC`` without
``ENDPROC``, a name used by an instruction but never declared, a robtarget whose quaternion
is not of unit length) raises :class:`RapidSyntaxError` naming the line, so a test that parses
a module also checks that a controller could load it.

Data layouts (ABB RAPID reference, the data types used by the export):

- ``robtarget`` = ``[trans [x, y, z] mm, rot [q1, q2, q3, q4] (q1 = w), robconf [cf1, cf4,
  cf6, cfx], extax [eax_a .. eax_f] (9E+09 = axis not used)]``;
- ``tooldata`` = ``[robhold, tframe pose, tload [mass kg, cog [x, y, z] mm, aom quaternion,
  ix, iy, iz]]``;
- ``wobjdata`` = ``[robhold, ufprog, ufmec string, uframe pose, oframe pose]``;
- ``speeddata`` = ``[v_tcp mm/s, v_ori deg/s, v_leax mm/s, v_reax deg/s]``.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

#: A robtarget quaternion must have this unit norm within this tolerance (RAPID accepts a
#: slightly unnormalised one; the export writes 7 decimals).
QUAT_NORM_TOLERANCE = 1e-5

_IDENT = re.compile(r'[A-Za-z][A-Za-z0-9_]{0,31}$')
_TOKEN = re.compile(r'\s*(?:(?P<num>[-+]?(?:\d+\.?\d*|\.\d+)(?:[Ee][-+]?\d+)?)'
                    r'|(?P<str>"[^"]*")|(?P<word>[A-Za-z_][A-Za-z0-9_]*)|(?P<punct>[\[\],]))')
_DECL = re.compile(r'^(PERS|CONST|VAR)\s+([A-Za-z]\w*)\s+([A-Za-z]\w*)\s*:=\s*(.*);$')
_CALL = re.compile(r'^([A-Za-z]\w*)(?:\s+(.*))?;$')


class RapidSyntaxError(ValueError):
    """A module the reader (and a controller) would refuse; the message names the line."""


@dataclass(frozen=True)
class RobTarget:
    """A ``robtarget`` constant.

    :ivar position_mm: translation (x, y, z) in the work object, mm.
    :ivar quat_wxyz: orientation ``[q1, q2, q3, q4]`` = (w, x, y, z).
    :ivar robconf: (4,) axis configuration.
    :ivar extax: (6,) external axes (9E+09 = not used).
    """

    position_mm: Tuple[float, ...]
    quat_wxyz: Tuple[float, ...]
    robconf: Tuple[float, ...]
    extax: Tuple[float, ...]


@dataclass(frozen=True)
class Instruction:
    """One instruction call in a ``PROC``.

    :ivar name: e.g. ``'MoveL'``.
    :ivar args: positional arguments as text, e.g. ``['p0001', 'vScan', 'fine', 'tScanner']``.
    :ivar switches: optional arguments, e.g. ``{'WObj': 'wCasing'}`` or ``{'Off': None}``.
    :ivar line: 1-based line number in the module.
    """

    name: str
    args: Tuple[str, ...]
    switches: Dict[str, Optional[str]]
    line: int


@dataclass
class RapidModule:
    """A parsed module.

    :ivar name: the module name.
    :ivar data: declared data: name -> (storage, type, value) with the value a nested list.
    :ivar procs: procedure name -> its instructions in order.
    :ivar comments: the text of every ``!`` comment, in order.
    """

    name: str
    data: Dict[str, Tuple[str, str, Any]] = field(default_factory=dict)
    procs: Dict[str, List[Instruction]] = field(default_factory=dict)
    comments: List[str] = field(default_factory=list)

    def of_type(self, type_name: str) -> Dict[str, Any]:
        """Return name -> value of every declaration of ``type_name``, in file order."""
        return {n: v for n, (_, t, v) in self.data.items() if t == type_name}

    def robtarget(self, name: str) -> RobTarget:
        """Return the robtarget ``name`` decoded (see :class:`RobTarget`)."""
        storage, type_name, value = self.data[name]
        if type_name != 'robtarget':
            raise KeyError(f'{name} is a {type_name}, not a robtarget')
        return _robtarget(name, value)

    def robtargets(self) -> Dict[str, RobTarget]:
        """Return every robtarget, in file order."""
        return {n: _robtarget(n, v) for n, v in self.of_type('robtarget').items()}


def _fail(line: int, message: str) -> None:
    raise RapidSyntaxError(f'line {line}: {message}')


def parse_aggregate(text: str, line: int = 0) -> Any:
    """Parse a RAPID literal: a number, string, ``TRUE``/``FALSE`` or a nested ``[...]``.

    :param text: the literal.
    :param line: line number for messages.
    :returns: float, str, bool or nested lists of them.
    :raises RapidSyntaxError: on anything else.
    """
    tokens: List[Tuple[str, str]] = []
    pos = 0
    text = text.strip()
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            _fail(line, f'unexpected text {text[pos:pos + 20]!r}')
        kind = m.lastgroup or ''
        tokens.append((kind, m.group(kind)))
        pos = m.end()
        while pos < len(text) and text[pos].isspace():
            pos += 1

    def value(i: int) -> Tuple[Any, int]:
        if i >= len(tokens):
            _fail(line, 'literal ends early')
        kind, tok = tokens[i]
        if kind == 'num':
            return float(tok), i + 1
        if kind == 'str':
            return tok[1:-1], i + 1
        if kind == 'word' and tok.upper() in ('TRUE', 'FALSE'):
            return tok.upper() == 'TRUE', i + 1
        if tok == '[':
            items: List[Any] = []
            i += 1
            while True:
                item, i = value(i)
                items.append(item)
                if i >= len(tokens):
                    _fail(line, 'a [ is not closed')
                if tokens[i][1] == ']':
                    return items, i + 1
                if tokens[i][1] != ',':
                    _fail(line, f'expected , or ] but got {tokens[i][1]!r}')
                i += 1
        _fail(line, f'unexpected {tok!r} in a literal')
        raise AssertionError  # unreachable

    result, end = value(0)
    if end != len(tokens):
        _fail(line, f'text after the literal: {tokens[end][1]!r}')
    return result


def _numbers(value: Any, n: int, what: str) -> Tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n or \
            not all(isinstance(v, float) for v in value):
        raise RapidSyntaxError(f'{what} must be a list of {n} numbers, got {value!r}')
    return tuple(value)


def _robtarget(name: str, value: Any) -> RobTarget:
    if not isinstance(value, list) or len(value) != 4:
        raise RapidSyntaxError(f'robtarget {name} must have 4 components, got {value!r}')
    pos = _numbers(value[0], 3, f'{name}.trans')
    quat = _numbers(value[1], 4, f'{name}.rot')
    if abs(math.sqrt(sum(q * q for q in quat)) - 1.0) > QUAT_NORM_TOLERANCE:
        raise RapidSyntaxError(f'robtarget {name}: quaternion {quat} is not of unit length')
    return RobTarget(position_mm=pos, quat_wxyz=quat,
                     robconf=_numbers(value[2], 4, f'{name}.robconf'),
                     extax=_numbers(value[3], 6, f'{name}.extax'))


def _call(text: str, line: int) -> Instruction:
    m = _CALL.match(text)
    if not m:
        _fail(line, f'not an instruction call: {text!r}')
    name, rest = m.group(1), (m.group(2) or '').strip()
    args: List[str] = []
    switches: Dict[str, Optional[str]] = {}
    for part in [p.strip() for p in rest.split(',')] if rest else []:
        # switches can follow an argument without a comma: 'tScanner \WObj:=wCasing'
        pieces = part.split('\\')
        head = pieces[0].strip()
        if head:
            args.append(head)
        for sw in pieces[1:]:
            key, _, val = sw.partition(':=')
            if not _IDENT.match(key.strip()):
                _fail(line, f'bad optional argument {sw!r}')
            switches[key.strip()] = val.strip() or None
        if not head and len(pieces) == 1:
            _fail(line, f'empty argument in {text!r}')
    return Instruction(name=name, args=tuple(args), switches=switches, line=line)


def parse_rapid(text: str) -> RapidModule:
    """Parse a module written by :func:`casescan_planner.core.export.rapid_module`.

    :param text: the ``.mod`` text.
    :returns: the module.
    :raises RapidSyntaxError: naming the line of the first problem (see the module doc).
    """
    lines = text.split('\n')
    module: Optional[RapidModule] = None
    proc: Optional[str] = None
    ended = False
    for number, raw in enumerate(lines, start=1):
        code, _, comment = raw.partition('!')
        code = code.strip()
        if comment and module is not None:
            module.comments.append(comment.strip())
        if not code:
            continue
        if ended:
            _fail(number, f'text after ENDMODULE: {code!r}')
        if module is None:
            m = re.match(r'^MODULE\s+(\S+)$', code)
            if not m or not _IDENT.match(m.group(1)):
                _fail(number, f'a module starts with "MODULE <identifier>", got {code!r}')
            module = RapidModule(name=m.group(1))
            continue
        if code == 'ENDMODULE':
            if proc is not None:
                _fail(number, f'PROC {proc} has no ENDPROC')
            ended = True
            continue
        if proc is None:
            m = re.match(r'^PROC\s+([A-Za-z]\w*)\(\)$', code)
            if m:
                proc = m.group(1)
                if proc in module.procs:
                    _fail(number, f'PROC {proc} declared twice')
                module.procs[proc] = []
                continue
            m = _DECL.match(code)
            if not m:
                _fail(number, f'expected a data declaration or PROC, got {code!r}')
            storage, type_name, name, literal = m.groups()
            if not _IDENT.match(name):
                _fail(number, f'bad identifier {name!r}')
            if name in module.data:
                _fail(number, f'{name} declared twice')
            module.data[name] = (storage, type_name, parse_aggregate(literal, number))
            continue
        if code == 'ENDPROC':
            proc = None
            continue
        module.procs[proc].append(_call(code, number))
    if module is None:
        raise RapidSyntaxError('no MODULE in the text')
    if not ended:
        raise RapidSyntaxError(f'module {module.name} has no ENDMODULE')
    _check_references(module)
    return module


#: Instruction -> (argument index, the data type it must name).
_REFERENCES = {'MoveL': ((0, 'robtarget'), (1, 'speeddata'), (3, 'tooldata')),
               'MoveJ': ((0, 'robtarget'), (1, 'speeddata'), (3, 'tooldata'))}


def _check_references(module: RapidModule) -> None:
    for body in module.procs.values():
        for ins in body:
            for index, type_name in _REFERENCES.get(ins.name, ()):
                if index >= len(ins.args):
                    _fail(ins.line, f'{ins.name} lacks argument {index + 1}')
                name = ins.args[index]
                if module.data.get(name, ('', '', None))[1] != type_name:
                    _fail(ins.line, f'{ins.name} uses {name!r}, which is no declared '
                                    f'{type_name}')
            wobj = ins.switches.get('WObj')
            if wobj is not None and module.data.get(wobj, ('', '', None))[1] != 'wobjdata':
                _fail(ins.line, f'{ins.name} uses work object {wobj!r}, which is not declared')
