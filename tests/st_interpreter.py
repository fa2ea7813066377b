"""A small interpreter of IEC 61131-3 Structured Text, for the subset that
``cmmsd export --target st`` writes (test equipment: an independent reading of the
generated text, not the generator's own model).

Function blocks with VAR_INPUT / VAR_OUTPUT / VAR / VAR CONSTANT sections (scalars
and one-dimensional arrays with bounds, initial values), assignments, IF / ELSIF /
ELSE, WHILE with EXIT, FOR, expressions with the usual precedence (OR < AND <
comparison < + - < * / MOD < unary), ABS, SQRT, EXPT, LOG, TRUNC, DINT_TO_LREAL,
LREAL_TO_DINT, LREAL_TO_LINT, LINT_TO_DINT, CONCAT and MID; LREAL arithmetic in IEEE
double (Python floats), DINT and LINT in Python ints (integer division truncating toward
zero, exactly), BOOL in Python bools, DINT AND/OR as bitwise, STRING(n) in Python str
(with '$N'-style escapes; an assignment longer than n is cut to n, as a PLC does).
An instance keeps its variables between calls, as a PLC's does."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

TOKEN = re.compile(r"""\s*(?:
    (?P<comment>\(\*.*?\*\))
  | (?P<string>'(?:\$.|[^'$])*')
  | (?P<number>\d+\.(?!\.)\d*(?:[eE][-+]?\d+)?|\d+[eE][-+]?\d+|\d+)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<op>:=|<=|>=|<>|\.\.|[-+*/()\[\];:,=<>.])
)""", re.S | re.X)
KEYWORDS = {"IF", "THEN", "ELSIF", "ELSE", "END_IF", "WHILE", "DO", "END_WHILE", "FOR",
            "TO", "END_FOR", "EXIT", "AND", "OR", "NOT", "TRUE", "FALSE", "MOD"}
ESCAPES = {"N": "\n", "L": "\n", "R": "\r", "T": "\t", "$": "$", "'": "'"}


def string_literal(token: str) -> str:
    """The text of an ST string literal (quotes removed, $ escapes read)."""
    return re.sub(r"\$(.)", lambda m: ESCAPES[m.group(1).upper()], token[1:-1])


def tokenize(text: str) -> list[str]:
    tokens, position = [], 0
    text = text.rstrip()
    while position < len(text):
        match = TOKEN.match(text, position)
        if not match or match.end() == position:
            raise SyntaxError(f"cannot read ST at {text[position:position + 30]!r}")
        position = match.end()
        if match.group("comment") is None:
            tokens.append(match.group("string") or match.group("number")
                          or match.group("name") or match.group("op"))
    return tokens


@dataclass
class Variable:
    kind: str
    low: int | None = None
    values: list | None = None
    value: object = None
    length: int | None = None  # a STRING's declared length


@dataclass
class Block:
    name: str
    variables: dict[str, Variable] = field(default_factory=dict)
    body: list = field(default_factory=list)


class _Break(Exception):
    pass


class Parser:
    def __init__(self, tokens: list[str]):
        self.tokens, self.i = tokens, 0

    def peek(self, offset: int = 0) -> str | None:
        j = self.i + offset
        return self.tokens[j] if j < len(self.tokens) else None

    def take(self, expected: str | None = None) -> str:
        token = self.tokens[self.i]
        if expected is not None and token.upper() != expected:
            raise SyntaxError(f"expected {expected}, found {token!r} at token {self.i}")
        self.i += 1
        return token

    def blocks(self) -> dict[str, Block]:
        found = {}
        while self.peek() is not None:
            self.take("FUNCTION_BLOCK")
            block = Block(self.take())
            while self.peek().upper() in ("VAR_INPUT", "VAR_OUTPUT", "VAR"):
                self.declarations(block)
            block.body = self.statements({"END_FUNCTION_BLOCK"})
            self.take("END_FUNCTION_BLOCK")
            found[block.name] = block
        return found

    def declarations(self, block: Block) -> None:
        self.take()
        if self.peek().upper() == "CONSTANT":
            self.take()
        while self.peek().upper() != "END_VAR":
            name = self.take()
            self.take(":")
            if self.peek().upper() == "ARRAY":
                self.take()
                self.take("[")
                low = int(self.take())
                self.take("..")
                high = int(self.take())
                self.take("]")
                self.take("OF")
                kind = self.take().upper()
                values = [_zero(kind)] * (high - low + 1)
                if self.peek() == ":=":
                    self.take()
                    self.take("[")
                    values = []
                    while True:
                        values.append(self.literal(kind))
                        if self.peek() == "]":
                            break
                        self.take(",")
                    self.take("]")
                block.variables[name] = Variable(kind, low, values)
            else:
                kind = self.take().upper()
                length = None
                if kind == "STRING":
                    length = 80  # IEC 61131-3's default length
                    if self.peek() == "(":
                        self.take()
                        length = int(self.take())
                        self.take(")")
                value = _zero(kind)
                if self.peek() == ":=":
                    self.take()
                    value = self.literal(kind)
                    if length is not None and len(value) > length:
                        raise SyntaxError(f"{name}: initial value longer than STRING({length})")
                block.variables[name] = Variable(kind, value=value, length=length)
            self.take(";")
        self.take("END_VAR")

    def literal(self, kind: str):
        sign = 1
        if self.peek() == "-":
            self.take()
            sign = -1
        token = self.take()
        if token.startswith("'"):
            return string_literal(token)
        if token.upper() in ("TRUE", "FALSE"):
            return token.upper() == "TRUE"
        if kind == "LREAL":
            return sign * float(token)
        return sign * int(token)

    def statements(self, ends: set[str]) -> list:
        body = []
        while self.peek().upper() not in ends:
            body.append(self.statement())
        return body

    def statement(self):
        word = self.peek().upper()
        if word == "IF":
            self.take()
            branches = [(self.expression(), None)]
            self.take("THEN")
            branches[0] = (branches[0][0], self.statements({"ELSIF", "ELSE", "END_IF"}))
            otherwise = []
            while self.peek().upper() == "ELSIF":
                self.take()
                condition = self.expression()
                self.take("THEN")
                branches.append((condition, self.statements({"ELSIF", "ELSE", "END_IF"})))
            if self.peek().upper() == "ELSE":
                self.take()
                otherwise = self.statements({"END_IF"})
            self.take("END_IF")
            self.take(";")
            return ("if", branches, otherwise)
        if word == "WHILE":
            self.take()
            condition = self.expression()
            self.take("DO")
            body = self.statements({"END_WHILE"})
            self.take("END_WHILE")
            self.take(";")
            return ("while", condition, body)
        if word == "FOR":
            self.take()
            name = self.take()
            self.take(":=")
            start = self.expression()
            self.take("TO")
            stop = self.expression()
            self.take("DO")
            body = self.statements({"END_FOR"})
            self.take("END_FOR")
            self.take(";")
            return ("for", name, start, stop, body)
        if word == "EXIT":
            self.take()
            self.take(";")
            return ("exit",)
        target = self.target()
        self.take(":=")
        value = self.expression()
        self.take(";")
        return ("assign", target, value)

    def target(self):
        name = self.take()
        if self.peek() == "[":
            self.take()
            index = self.expression()
            self.take("]")
            return ("index", name, index)
        return ("name", name)

    # precedence: OR < AND < comparison < additive < multiplicative < unary
    def expression(self):
        left = self.conjunction()
        while self.peek() and self.peek().upper() == "OR":
            self.take()
            left = ("or", left, self.conjunction())
        return left

    def conjunction(self):
        left = self.comparison()
        while self.peek() and self.peek().upper() == "AND":
            self.take()
            left = ("and", left, self.comparison())
        return left

    def comparison(self):
        left = self.additive()
        while self.peek() in ("=", "<>", "<", ">", "<=", ">="):
            op = self.take()
            left = (op, left, self.additive())
        return left

    def additive(self):
        left = self.multiplicative()
        while self.peek() in ("+", "-"):
            op = self.take()
            left = (op, left, self.multiplicative())
        return left

    def multiplicative(self):
        left = self.unary()
        while self.peek() in ("*", "/") or (self.peek() or "").upper() == "MOD":
            op = self.take().upper()
            left = (op, left, self.unary())
        return left

    def unary(self):
        token = self.peek()
        if token == "-":
            self.take()
            return ("neg", self.unary())
        if token.upper() == "NOT":
            self.take()
            return ("not", self.unary())
        return self.primary()

    def primary(self):
        token = self.take()
        if token == "(":
            inner = self.expression()
            self.take(")")
            return inner
        if token.startswith("'"):
            return ("const", string_literal(token))
        if re.fullmatch(r"\d+", token):
            return ("const", int(token))
        if re.fullmatch(r"\d[\d.eE+-]*", token):
            return ("const", float(token))
        if token.upper() in ("TRUE", "FALSE"):
            return ("const", token.upper() == "TRUE")
        if self.peek() == "(":  # ABS(x), SQRT(x), EXPT(x, y), TRUNC(x), conversions
            self.take()
            arguments = [self.expression()]
            while self.peek() == ",":
                self.take()
                arguments.append(self.expression())
            self.take(")")
            return ("call", token.upper(), arguments)
        if self.peek() == "[":
            self.take()
            index = self.expression()
            self.take("]")
            return ("index", token, index)
        return ("name", token)


def _zero(kind: str):
    return {"LREAL": 0.0, "DINT": 0, "LINT": 0, "BOOL": False, "STRING": ""}[kind]


class Instance:
    """One function block instance: ``instance(Input=value, ...)`` runs its body once;
    its variables (outputs included) are read as attributes."""

    def __init__(self, block: Block):
        self.block = block
        self.vars = {name: Variable(v.kind, v.low, None if v.values is None else list(v.values),
                                    v.value, v.length) for name, v in block.variables.items()}

    def __call__(self, **inputs):
        for name, value in inputs.items():
            variable = self.vars[name]
            if variable.values is not None:
                variable.values = list(value)
            else:
                variable.value = _coerce(variable.kind, value)
        self._run(self.block.body)
        return self

    def __getattr__(self, name):
        variable = self.__dict__["vars"][name]
        return variable.values if variable.values is not None else variable.value

    def _run(self, body) -> None:
        for statement in body:
            kind = statement[0]
            if kind == "assign":
                value = self._eval(statement[2])
                target = statement[1]
                variable = self.vars[target[1]]
                if target[0] == "index":
                    variable.values[self._eval(target[2]) - variable.low] = \
                        _coerce(variable.kind, value)
                else:
                    variable.value = _coerce(variable.kind, value)
                    if variable.length is not None:
                        variable.value = variable.value[:variable.length]
            elif kind == "if":
                for condition, branch in statement[1]:
                    if self._eval(condition):
                        self._run(branch)
                        break
                else:
                    self._run(statement[2])
            elif kind == "while":
                try:
                    while self._eval(statement[1]):
                        self._run(statement[2])
                except _Break:
                    pass
            elif kind == "for":
                name, start, stop, body = statement[1:]
                self.vars[name].value = self._eval(start)
                while self.vars[name].value <= self._eval(stop):
                    self._run(body)
                    self.vars[name].value += 1
            elif kind == "exit":
                raise _Break

    def _eval(self, node):
        op = node[0]
        if op == "const":
            return node[1]
        if op == "name":
            variable = self.vars[node[1]]
            return variable.value
        if op == "index":
            variable = self.vars[node[1]]
            return variable.values[self._eval(node[2]) - variable.low]
        if op == "call":
            arguments = [self._eval(a) for a in node[2]]
            name, argument = node[1], arguments[0]
            if name == "ABS":
                return abs(argument)
            if name == "DINT_TO_LREAL":
                return float(argument)
            if name == "SQRT":
                return math.sqrt(argument) if argument >= 0.0 else math.nan
            if name == "EXPT":  # LREAL ** LREAL: the C library's pow, as Python's
                return float(argument) ** float(arguments[1])
            if name == "TRUNC":
                return int(argument)
            if name in ("LREAL_TO_DINT", "LREAL_TO_LINT"):
                return int(round(argument))
            if name == "LINT_TO_DINT":
                return int(argument)
            if name == "LOG":  # the C library's log10, as Python's
                return math.log10(argument) if argument > 0.0 else math.nan
            if name == "CONCAT":
                return "".join(arguments)
            if name == "MID":  # MID(IN, L, P): L characters from position P (1-based)
                text, length, position = arguments
                return text[position - 1:position - 1 + length]
            raise NameError(name)
        if op == "neg":
            return -self._eval(node[1])
        if op == "not":
            value = self._eval(node[1])
            return (not value) if isinstance(value, bool) else ~value
        a, b = self._eval(node[1]), self._eval(node[2])
        if op in ("and", "or"):
            if isinstance(a, bool) and isinstance(b, bool):
                return (a and b) if op == "and" else (a or b)
            return (a & b) if op == "and" else (a | b)  # DINT bit operations
        if op == "+":
            return a + b
        if op == "-":
            return a - b
        if op == "*":
            return a * b
        if op == "/":
            if isinstance(a, float) or isinstance(b, float):
                return _divide(float(a), float(b))
            quotient = abs(a) // abs(b)  # exact, toward zero
            return quotient if (a >= 0) == (b > 0) else -quotient
        if op == "MOD":
            return a - b * (abs(a) // abs(b) if (a >= 0) == (b > 0) else -(abs(a) // abs(b)))
        return {"=": a == b, "<>": a != b, "<": a < b, ">": a > b, "<=": a <= b,
                ">=": a >= b}[op]


def _divide(a: float, b: float) -> float:
    """IEEE division (Python raises where the PLC's FPU gives inf or NaN)."""
    if b == 0.0:
        if a == 0.0 or math.isnan(a):
            return math.nan
        return math.copysign(math.inf, a) * math.copysign(1.0, b)
    return a / b


def _coerce(kind: str, value):
    if kind == "LREAL":
        return float(value)
    if kind in ("DINT", "LINT"):
        return int(value)
    if kind == "STRING":
        if not isinstance(value, str):
            raise TypeError(f"a STRING cannot take {value!r}")
        return value
    return bool(value)


def load(text: str) -> dict[str, Block]:
    """The function blocks of an ST file, by name."""
    return Parser(tokenize(text)).blocks()
