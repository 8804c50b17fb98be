"""The ORG library: symbols, the fuzzy core, sensing, instincts, long-term goals,
decisions, learning and speculation. Plain numpy; no messaging."""

from org_agent.factory import make_org, org_from_state, space_for
from org_agent.memory import Core, Reaction
from org_agent.org import Decision, Org
from org_agent.properties import EXTERNAL, INTERNAL, LONGTERM, REACTIVE, SETS, P, PropertySpace
from org_agent.rules import INSTINCTS, RuleError, parse_rule, rule_text
from org_agent.speculation import Experiment, SpecJob, SpecResult, run_alternate, speculate
from org_agent.symbols import MemoryObject, PropertyObject, StimulusBatch

__all__ = [
    "make_org", "org_from_state", "space_for", "Core", "Reaction", "Decision", "Org", "EXTERNAL", "INTERNAL",
    "LONGTERM", "REACTIVE", "SETS", "P", "PropertySpace", "INSTINCTS", "RuleError", "parse_rule", "rule_text",
    "Experiment", "SpecJob", "SpecResult", "run_alternate", "speculate", "MemoryObject", "PropertyObject",
    "StimulusBatch",
]
