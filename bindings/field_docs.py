#!/usr/bin/env python3
"""Collects the comments of the data members of every struct/class in libg3ar's public headers.

Writes a C++ header with kFieldDocs (class, field, comment) and kClassBases (class, base) that
MakeDataclass (bindings/helpers.h) uses to give each bound property the header's comment as its
docstring. A member's comment is the block of `//` lines directly above it (no blank line between)
followed by a trailing `//` comment on its line (and comment lines aligned under that one).

Usage: field_docs.py OUTPUT_HEADER [HEADER_ROOT]   (HEADER_ROOT: libg3ar/include/g3ar)
The output is sorted and only rewritten when its content changes.
"""

import os
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

KEYWORDS_SKIPPED_DECLARATIONS = {
    "using", "typedef", "friend", "static", "static_assert", "template", "operator", "virtual",
    "explicit", "inline", "constexpr", "consteval", "extern", "namespace", "enum", "return",
}
ACCESS_SPECIFIERS = {"public", "private", "protected"}
CLASS_KEYS = {"struct", "class", "union"}
NOT_NAMES = {"const", "volatile", "mutable", "unsigned", "signed", "long", "short", "int", "double",
             "float", "char", "bool", "auto", "final", "override", "noexcept"}


@dataclass
class Token:
    kind: str  # "id", "num", "str", "punct", "comment"
    text: str
    line: int
    column: int
    alone: bool = False  # comments: nothing but whitespace before them on their line


def tokenize(source: str) -> List[Token]:
    """C++ tokens with line numbers; preprocessor lines and block comments are dropped."""
    tokens: List[Token] = []
    i, line, line_start, n = 0, 1, 0, len(source)
    code_on_line = False
    while i < n:
        c = source[i]
        if c == "\n":
            line, line_start, code_on_line = line + 1, i + 1, False
            i += 1
        elif c in " \t\r\f\v":
            i += 1
        elif c == "\\" and source.startswith("\\\n", i):
            line, line_start = line + 1, i + 2
            i += 2
        elif c == "#" and not code_on_line:
            # Preprocessor directive, continued by trailing backslashes.
            while i < n and source[i] != "\n":
                if source.startswith("\\\n", i):
                    line, line_start = line + 1, i + 2
                    i += 2
                    continue
                if source.startswith("//", i):
                    break
                if source.startswith("/*", i):
                    end = source.find("*/", i + 2)
                    end = n if end < 0 else end + 2
                    line += source.count("\n", i, end)
                    i = end
                    continue
                i += 1
            while i < n and source[i] != "\n":  # a trailing // comment of the directive
                i += 1
        elif source.startswith("//", i):
            end = source.find("\n", i)
            end = n if end < 0 else end
            tokens.append(Token("comment", source[i:end], line, i - line_start, alone=not code_on_line))
            i = end
        elif source.startswith("/*", i):
            end = source.find("*/", i + 2)
            end = n if end < 0 else end + 2
            line_start_inside = source.rfind("\n", i, end)
            line += source.count("\n", i, end)
            if line_start_inside >= 0:
                line_start = line_start_inside + 1
            i = end
        elif c == '"' or c == "'" or (c == "R" and source.startswith('R"', i)) or (
                c in "uUL8" and re.match(r'(u8|u|U|L)R?["\']', source[i:i + 4])):
            start = i
            prefix = re.match(r'(u8|u|U|L)?(R)?', source[i:]).group(0)
            i += len(prefix)
            if prefix.endswith("R"):
                delimiter_end = source.find("(", i)
                delimiter = source[i + 1:delimiter_end]
                end = source.find(")" + delimiter + '"', delimiter_end)
                end = n if end < 0 else end + len(delimiter) + 2
            else:
                quote = source[i]
                end = i + 1
                while end < n and source[end] != quote:
                    end += 2 if source[end] == "\\" else 1
                end += 1
            line += source.count("\n", start, end)
            tokens.append(Token("str", source[start:end], line, start - line_start))
            code_on_line = True
            i = end
        elif c.isalpha() or c == "_":
            match = re.match(r"[A-Za-z_]\w*", source[i:])
            tokens.append(Token("id", match.group(0), line, i - line_start))
            code_on_line = True
            i += len(match.group(0))
        elif c.isdigit() or (c == "." and i + 1 < n and source[i + 1].isdigit()):
            match = re.match(r"[0-9.][0-9A-Za-z_.']*([eEpP][+-][0-9A-Za-z_.']*)?", source[i:])
            tokens.append(Token("num", match.group(0), line, i - line_start))
            code_on_line = True
            i += len(match.group(0))
        else:
            for punct in ("::", "->", "==", "!=", "<=", ">=", "&&", "||", "+=", "-=", "*=", "/="):
                if source.startswith(punct, i):
                    break
            else:
                punct = c
            tokens.append(Token("punct", punct, line, i - line_start))
            code_on_line = True
            i += len(punct)
    return tokens


@dataclass
class ClassInfo:
    name: str
    header: str
    bases: List[str] = field(default_factory=list)
    docs: Dict[str, str] = field(default_factory=dict)
    public: bool = True  # access of the members being parsed (only public ones are recorded)


class HeaderParser:
    def __init__(self, tokens: List[Token], header: str):
        self.code = [t for t in tokens if t.kind != "comment"]
        self.header = header
        self.classes: List[ClassInfo] = []
        # Comments by line: comment-only lines, and trailing comments after code.
        self.alone_comments: Dict[int, Token] = {}
        self.trailing_comments: Dict[int, Token] = {}
        for token in tokens:
            if token.kind == "comment":
                (self.alone_comments if token.alone else self.trailing_comments)[token.line] = token
        self.code_lines = {t.line for t in self.code}
        self.used_comment_lines: set = set()

    # --- Scopes -------------------------------------------------------------------------------

    def parse(self) -> List[ClassInfo]:
        self.parse_scope(0, None)
        return self.classes

    def skip_balanced(self, i: int) -> int:
        """i at an opening bracket; returns the index after its match."""
        pairs = {"{": "}", "(": ")", "[": "]"}
        stack = [pairs[self.code[i].text]]
        i += 1
        while i < len(self.code) and stack:
            text = self.code[i].text
            if text in pairs:
                stack.append(pairs[text])
            elif text == stack[-1]:
                stack.pop()
            elif text in ("}", ")", "]"):
                # Mismatched closer: give up on this group rather than run past the scope.
                return i
            i += 1
        return i

    def parse_scope(self, i: int, cls: Optional[ClassInfo], qualifier: str = "") -> int:
        """Parses declarations from i up to the closing brace of the scope; returns the index
        after that brace (or the end)."""
        while i < len(self.code):
            token = self.code[i]
            if token.text == "}":
                return i + 1
            if token.text == ";":
                i += 1
                continue
            if cls is not None and token.text in ACCESS_SPECIFIERS and self.peek(i + 1) == ":":
                cls.public = token.text == "public"
                i += 2
                continue
            i = self.parse_declaration(i, cls, qualifier)
        return i

    def peek(self, i: int) -> str:
        return self.code[i].text if i < len(self.code) else ""

    # --- Declarations -------------------------------------------------------------------------

    def parse_declaration(self, start: int, cls: Optional[ClassInfo], qualifier: str) -> int:
        """One declaration from start; returns the index after it."""
        i = start
        angle = 0  # template-argument depth, tracked only before an initializer
        seen_paren = False  # a '(' at depth 0 before any '=': a function declarator
        seen_assign = False
        first_words: List[str] = []
        while i < len(self.code):
            token = self.code[i]
            text = token.text
            if token.kind == "id" and len(first_words) < 64:
                first_words.append(text)
            if text == "operator":  # `operator<`, `operator()`: a function; skip to its parameters
                seen_paren = True
                i += 1
                if self.peek(i) == "(" and self.peek(i + 1) == ")":
                    i += 2
                while i < len(self.code) and self.code[i].text not in ("(", ";", "{", "}"):
                    i += 1
                continue
            if text == ";":  # (never inside template arguments, so `angle` cannot hide it)
                self.finish_declaration(start, i, cls, first_words, seen_paren)
                return i + 1
            if text == "}":  # end of the enclosing scope without ';'
                return i
            if text in ("(", "["):
                if text == "(" and angle == 0 and not seen_assign:
                    seen_paren = True
                i = self.skip_balanced(i)
                continue
            if not seen_assign and text == "<":
                angle += 1
            elif not seen_assign and text == ">" and angle > 0:
                angle -= 1
            elif text == "=" and angle == 0:
                seen_assign = True
            elif text == "," and angle == 0:
                seen_assign = False
            elif text == "{":
                return self.parse_brace(start, i, cls, qualifier, first_words, seen_paren, seen_assign)
            i += 1
        return i

    def parse_brace(self, start: int, brace: int, cls: Optional[ClassInfo], qualifier: str,
                    first_words: List[str], seen_paren: bool, seen_assign: bool) -> int:
        head = [t.text for t in self.code[start:brace]]
        words = strip_prefixes(head)
        if words and words[0] == "namespace" or head[:2] == ["extern", '"C"'] or (
                head and head[0] == "extern" and self.code[start + 1].kind == "str"):
            return self.parse_scope(brace + 1, None, "")
        if words and words[0] == "enum":
            return self.skip_to_semicolon(self.skip_balanced(brace))
        if words and words[0] in CLASS_KEYS and not seen_assign and not seen_paren:
            name, bases = class_head(words)
            if name is None:  # anonymous struct/union: its members are the enclosing class's
                end = self.parse_scope(brace + 1, cls, qualifier)
                return self.skip_to_semicolon(end)
            info = ClassInfo(qualifier + name, self.header, bases, public=words[0] != "class")
            self.classes.append(info)
            end = self.parse_scope(brace + 1, info, info.name + "::")
            return self.skip_to_semicolon(end)
        if seen_paren and not seen_assign:
            # A function definition; a constructor's initializer list may hold braces too.
            if not self.has_initializer_list(start, brace):
                return self.skip_balanced(brace)  # the body; no ';' follows a function definition
            i = brace
            while True:
                previous = self.code[i - 1]
                if previous.kind == "id" or previous.text == ">":  # `member_{...}` initializer
                    i = self.skip_balanced(i)
                    while i < len(self.code) and self.code[i].text not in ("{", ";", "}"):
                        if self.code[i].text in ("(", "["):
                            i = self.skip_balanced(i)
                        else:
                            i += 1
                    if i >= len(self.code) or self.code[i].text != "{":
                        return i + 1 if self.peek(i) == ";" else i
                    continue
                return self.skip_balanced(i)  # the body; no ';' follows a function definition
        # A brace initializer of a variable or data member: continue the declaration after it.
        return self.continue_declaration(start, self.skip_balanced(brace), cls, first_words, seen_paren)

    def has_initializer_list(self, start: int, brace: int) -> bool:
        """Whether a ':' follows the parameter list of the function declared from start."""
        i, after_parameters = start, False
        while i < brace:
            text = self.code[i].text
            if text in ("(", "["):
                after_parameters = after_parameters or text == "("
                i = self.skip_balanced(i)
                continue
            if text == ":" and after_parameters:
                return True
            i += 1
        return False

    def continue_declaration(self, start: int, i: int, cls: Optional[ClassInfo],
                             first_words: List[str], seen_paren: bool) -> int:
        while i < len(self.code):
            text = self.code[i].text
            if text == ";":
                self.finish_declaration(start, i, cls, first_words, seen_paren)
                return i + 1
            if text == "}":
                return i
            if text in ("(", "[", "{"):
                i = self.skip_balanced(i)
                continue
            i += 1
        return i

    def skip_to_semicolon(self, i: int) -> int:
        while i < len(self.code) and self.code[i].text not in (";", "}"):
            if self.code[i].text in ("(", "[", "{"):
                i = self.skip_balanced(i)
            else:
                i += 1
        return i + 1 if self.peek(i) == ";" else i

    # --- Data members -------------------------------------------------------------------------

    def finish_declaration(self, start: int, end: int, cls: Optional[ClassInfo], first_words: List[str],
                           seen_paren: bool) -> None:
        """A declaration start..end (the ';') inside cls: records its data members' comments."""
        if cls is None or seen_paren or not cls.public:
            return
        words = strip_prefixes([t.text for t in self.code[start:end]])
        if not words or words[0] in KEYWORDS_SKIPPED_DECLARATIONS or words[0] in CLASS_KEYS and (
                len(words) <= 3):  # `struct Foo;` or `class Foo final;`: a declaration only
            return
        if any(word in ("static", "typedef", "using", "friend", "operator") for word in first_words):
            return
        names = self.declarator_names(start, end)
        if not names:
            return
        doc = self.member_doc(self.code[start].line, self.code[end].line)
        for name in names:
            if doc and name not in cls.docs:
                cls.docs[name] = doc
            else:
                cls.docs.setdefault(name, "")

    def declarator_names(self, start: int, end: int) -> List[str]:
        """The names declared by `Type a = 1, b{2}, c[3];`."""
        names: List[str] = []
        angle, in_init, last_id = 0, False, None
        i = start
        while i <= end:
            token = self.code[i]
            text = token.text
            if text in ("(", "[", "{"):
                if not in_init and text in ("[", "{") and last_id:
                    names.append(last_id)
                    last_id, in_init = None, True
                i = self.skip_balanced(i)
                continue
            if not in_init:
                if text == "<":
                    angle += 1
                elif text == ">" and angle > 0:
                    angle -= 1
                elif token.kind == "id" and angle == 0 and text not in NOT_NAMES:
                    last_id = text
                elif angle == 0 and text in ("=", ":", ",", ";"):
                    if last_id:
                        names.append(last_id)
                    last_id, in_init = None, text in ("=", ":")
                elif text == "::" and angle == 0:
                    last_id = None
            elif text in (",", ";") and angle == 0:
                in_init, last_id = False, None
            i += 1
        return names

    def member_doc(self, first_line: int, last_line: int) -> str:
        parts: List[str] = []
        # The block of comment-only lines directly above.
        above: List[str] = []
        line = first_line - 1
        while line in self.alone_comments and line not in self.code_lines and line not in self.used_comment_lines:
            above.append(self.alone_comments[line].text)
            line -= 1
        parts.extend(reversed(above))
        # Trailing comments on the member's lines, and comment lines aligned under the last one.
        trailing = [self.trailing_comments[line] for line in range(first_line, last_line + 1)
                    if line in self.trailing_comments]
        parts.extend(token.text for token in trailing)
        if trailing:
            column, line = trailing[-1].column, trailing[-1].line + 1
            while (line in self.alone_comments and line not in self.code_lines
                   and self.alone_comments[line].column == column):
                parts.append(self.alone_comments[line].text)
                self.used_comment_lines.add(line)
                line += 1
        return join_comment(parts)


def strip_prefixes(words: List[str]) -> List[str]:
    """Drops `template <...>` and `[[attributes]]` from the front of a declaration's words."""
    out = list(words)
    changed = True
    while changed and out:
        changed = False
        if out[0] == "template" and len(out) > 1 and out[1] == "<":
            depth, j = 0, 1
            while j < len(out):
                depth += {"<": 1, ">": -1}.get(out[j], 0)
                j += 1
                if depth == 0:
                    break
            out, changed = out[j:], True
        elif out[:2] == ["[", "["]:
            j = 2
            while j + 1 < len(out) and out[j:j + 2] != ["]", "]"]:
                j += 1
            out, changed = out[j + 2:], True
    return out


def class_head(words: List[str]) -> Tuple[Optional[str], List[str]]:
    """`struct [[attr]] Name final : public Base<T>, Other` -> ("Name", ["Base", "Other"])."""
    j, name = 1, None
    while j < len(words) and words[j] != ":":
        if words[j] in ("[", "alignas"):
            depth = 0
            while j < len(words):
                depth += {"[": 1, "(": 1, "]": -1, ")": -1}.get(words[j], 0)
                j += 1
                if depth == 0 and words[j - 1] in ("]", ")"):
                    break
            continue
        if re.match(r"[A-Za-z_]\w*$", words[j]) and words[j] not in ("final",) and name is None:
            name = words[j]
        elif words[j] == "<" and name is not None:  # a specialization's arguments
            break
        j += 1
    bases: List[str] = []
    if j < len(words) and words[j] == ":":
        current: List[str] = []
        depth = 0
        for word in words[j + 1:] + [","]:
            if word == "<":
                depth += 1
            elif word == ">":
                depth -= 1
            elif word == "," and depth == 0:
                names = [w for w in current if w not in ("public", "private", "protected", "virtual")]
                if names:
                    bases.append(names[-1])
                current = []
            elif depth == 0 and re.match(r"[A-Za-z_]\w*$", word):
                current.append(word)
    return name, bases


def join_comment(lines: List[str]) -> str:
    texts = []
    for line in lines:
        text = re.sub(r"^//+!?<?", "", line).strip()
        if text:
            texts.append(text)
    return re.sub(r"\s+", " ", " ".join(texts)).strip()


def cpp_string(text: str) -> str:
    out = []
    for byte in text.encode("utf-8"):
        char = chr(byte)
        if char == "\\":
            out.append("\\\\")
        elif char == '"':
            out.append('\\"')
        elif char == "?":
            out.append("\\?")  # no trigraphs
        elif 0x20 <= byte < 0x7F:
            out.append(char)
        else:
            out.append("\\%03o" % byte)
    return '"' + "".join(out) + '"'


def collect(root: Path) -> List[ClassInfo]:
    classes: List[ClassInfo] = []
    for path in sorted(root.rglob("*.h")):
        source = path.read_text(encoding="utf-8")
        relative = path.relative_to(root.parent).as_posix()
        classes.extend(HeaderParser(tokenize(source), relative).parse())
    return classes


def render(classes: List[ClassInfo]) -> str:
    docs = sorted({(c.name, name, doc) for c in classes for name, doc in c.docs.items() if doc})
    bases = sorted({(c.name, index, base) for c in classes for index, base in enumerate(c.bases)})
    lines = [
        "// Generated by bindings/field_docs.py from the comments in libg3ar/include/g3ar: do not edit.",
        "#pragma once",
        "",
        "namespace g3ar::bindings {",
        "",
        "struct FieldDoc {",
        "  const char* cls;",
        "  const char* field;",
        "  const char* doc;",
        "};",
        "",
        "struct ClassBase {",
        "  const char* cls;",
        "  const char* base;",
        "};",
        "",
        "// Sorted by (class, field).",
        "inline constexpr FieldDoc kFieldDocs[] = {",
    ]
    lines += ["    {%s, %s, %s}," % (cpp_string(c), cpp_string(f), cpp_string(d)) for c, f, d in docs]
    if not docs:
        lines.append('    {"", "", ""},')
    lines += ["};", "", "// Base classes in declaration order.", "inline constexpr ClassBase kClassBases[] = {"]
    lines += ["    {%s, %s}," % (cpp_string(c), cpp_string(b)) for c, _, b in bases]
    if not bases:
        lines.append('    {"", ""},')
    lines += ["};", "", "}  // namespace g3ar::bindings", ""]
    return "\n".join(lines)


def write_if_changed(path: Path, text: str) -> bool:
    if path.exists() and path.read_text(encoding="utf-8") == text:
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(text, encoding="utf-8")
    os.replace(temporary, path)
    return True


def main(argv: List[str]) -> int:
    if len(argv) not in (2, 3) or argv[1] in ("-h", "--help"):
        print(__doc__.strip(), file=sys.stderr)
        return 2
    default_root = Path(__file__).resolve().parent.parent / "libg3ar" / "include" / "g3ar"
    root = Path(argv[2]) if len(argv) == 3 else default_root
    if not root.is_dir():
        print(f"field_docs.py: no header folder {root}", file=sys.stderr)
        return 1
    classes = collect(root)
    seen: Dict[str, str] = {}
    for info in classes:
        if info.name in seen and seen[info.name] != info.header and info.docs:
            print(f"field_docs.py: warning: {info.name} defined in {seen[info.name]} and {info.header}; "
                  "their field docs are merged", file=sys.stderr)
        seen.setdefault(info.name, info.header)
    write_if_changed(Path(argv[1]), render(classes))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
