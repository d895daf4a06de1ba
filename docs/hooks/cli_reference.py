"""The CLI reference, read off `acldss.cli.parser()` at build time: every command's usage and
options as argparse knows them, so the page cannot drift from the command."""

from __future__ import annotations

import argparse

WIDTH = 80  # usage lines wrapped as on an 80-column terminal, whatever the building one's width


def _commands(parser: argparse.ArgumentParser, words: tuple[str, ...]):
    """(words, help, parser) of every command that does something, depth first, in the parser's order."""
    subcommands = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    helps = {c.dest: c.help for s in subcommands for c in s._choices_actions}
    if parser.get_default("func") is not None:
        yield words, parser.description, parser
    for action in subcommands:
        for name, child in action.choices.items():
            child.description = child.description or helps.get(name)
            yield from _commands(child, (*words, name))


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _default(action: argparse.Action) -> str:
    if action.default in (None, argparse.SUPPRESS) or isinstance(action, argparse._StoreTrueAction):
        return ""
    if isinstance(action.default, list):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in action.default)
    return str(action.default)


def _options_table(parser: argparse.ArgumentParser) -> list[str]:
    formatter = parser._get_formatter()
    rows = []
    for action in parser._actions:
        if isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            continue
        name = ", ".join(action.option_strings) or action.dest
        if action.choices is not None:
            name += " {" + ",".join(map(str, action.choices)) + "}"
        elif action.option_strings and action.nargs != 0:
            name += f" {action.metavar or action.dest.upper()}"
        needed = "yes" if action.required or (not action.option_strings and action.nargs is None) else ""
        help_text = formatter._expand_help(action) if action.help else ""
        rows.append(f"| `{_cell(name)}` | {needed} | {_cell(_default(action))} | {_cell(help_text)} |")
    if not rows:
        return []
    return ["| option | required | default | what it does |", "|---|---|---|---|", *rows]


def markdown() -> str:
    from acldss.cli import parser

    root = parser()
    lines = []
    for words, description, command in _commands(root, ("acldss",)):
        command.formatter_class = lambda prog: argparse.HelpFormatter(prog, width=WIDTH)
        lines += [f"## {' '.join(words)}", ""]
        if description:
            lines += [description[0].upper() + description[1:] + ("" if description.endswith(".") else "."), ""]
        lines += ["```text", command.format_usage().strip(), "```", ""]
        lines += [*_options_table(command), ""]
    return "\n".join(lines)
