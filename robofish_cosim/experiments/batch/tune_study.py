"""The tune's Optuna study in OUT/study.db, kept as trials start and finish: opened and
checked to be this search's (name, space and settings), its trials re-read on a rerun (the
unfinished ones re-queued), and what `optuna-dashboard sqlite:///OUT/study.db` shows.  The
sampler's own study stays in memory (experiments/batch/tune.py says why)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from agents.tpe import require_optuna
from ...errors import InputError
from .tune_file import TuneSpec

STUDY_DB = "study.db"   # not an output moved away by a rerun: the state it resumes from
#: the tables that make an SQLite file Optuna's storage (any other table: another program's database)
OPTUNA_TABLES = {"studies", "version_info"}


def foreign_tables(path: Path) -> list[str] | None:
    """The tables of the SQLite file `path` when it is another program's database (it has tables,
    but not Optuna's); None when it is missing, empty, Optuna's, or not SQLite at all (Optuna says so)."""
    import sqlite3
    if not path.is_file():
        return None
    try:
        con = sqlite3.connect(f"file:{path.resolve()}?mode=ro", uri=True)
        try:
            tables = sorted(r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'"))
        finally:
            con.close()
    except sqlite3.DatabaseError:
        return None
    return tables if tables and not OPTUNA_TABLES <= set(tables) else None


def decoded(spec: TuneSpec, params: dict[str, Any]) -> dict[str, Any]:
    """A trial's parameters as DQNConfig values (JSON text of list choices read back)."""
    return {p.name: json.loads(params[p.name]) if p.values is not None and any(isinstance(x, list) for x in p.values)
            else params[p.name] for p in spec.params}


def trial_record(key: str, number: int, params: dict, ok: bool, error, tb, objective, seeds) -> dict:
    return {"id": f"{key}/{number}", "key": key, "trial": number, "params": params, "status": "complete" if ok
            else "failed", "error": error, "traceback": tb, "objective": objective, "seeds": seeds}


class StudyStore:
    """The search's Optuna study in OUT/study.db as trials start and finish (the sampler's is in memory)."""

    def __init__(self, spec: TuneSpec, out: Path, key: str):
        optuna = require_optuna()
        from optuna.trial import TrialState
        self.spec, self.path, self.key, self.state = spec, out / STUDY_DB, key, TrialState
        from sqlalchemy.exc import SQLAlchemyError
        foreign = foreign_tables(self.path)
        if foreign is not None:  # Optuna would add its tables to it and use it
            raise InputError(f"--out {out}: {self.path}: an SQLite database of another program (tables "
                             f"{', '.join(foreign[:5])}{', ...' if len(foreign) > 5 else ''}), not an Optuna "
                             "study; remove it to start again") from None
        try:  # a file that is not SQLite, or a schema of another Optuna version (RuntimeError)
            self.storage = st = optuna.storages.RDBStorage(f"sqlite:///{self.path.resolve()}")
            names = [s.study_name for s in st.get_all_studies()]
        except (SQLAlchemyError, RuntimeError) as e:
            raise InputError(f"--out {out}: {self.path}: not an Optuna study that Optuna {optuna.__version__} reads "
                             f"({str(e).splitlines()[0]}); remove it to start again") from None
        if names and spec.name not in names:
            self.refuse(f"study {', '.join(map(repr, names))}, not {spec.name!r}")
        if spec.name in names:
            self.study_id = st.get_study_id_from_name(spec.name)
            attrs = st.get_study_user_attrs(self.study_id)
            if attrs.get("key") != key:
                self.refuse(spec.difference(attrs.get("space"), attrs.get("settings") or {}))
        else:
            self.study_id = st.create_new_study([optuna.study.StudyDirection.MAXIMIZE], spec.name)
            for k, v in (("key", key), ("source", spec.source), ("space", spec.space()), ("settings", spec.settings())):
                st.set_study_user_attr(self.study_id, k, v)
        self.queued: dict[int, tuple[int, dict]] = {}  # search trial -> (trial id, params) of a WAITING trial

    def refuse(self, what: str):
        raise InputError(f"--out {self.path.parent}: {self.path} holds trials of another search ({what}; of "
                         f"{self.spec.source}); use another output folder, or remove it to start again")

    def load(self) -> dict[int, dict]:
        """The last finished trial of each search trial, as records; unfinished ones re-queued."""
        previous: dict[int, dict] = {}
        for t in self.storage.get_all_trials(self.study_id, deepcopy=False):
            n, params = t.user_attrs.get("trial", t.number), decoded(self.spec, t.params)
            if not t.state.is_finished():
                self.requeue(n, self.storage.get_trial_id_from_study_id_trial_number(self.study_id, t.number), params)
            elif t.state in (self.state.COMPLETE, self.state.FAIL):
                ok, ua = t.state == self.state.COMPLETE, t.user_attrs
                previous[n] = trial_record(self.key, n, params, ok, ua.get("error"), ua.get("traceback"),
                                           t.value if ok else None, ua.get("seeds"))
        return previous

    def start(self, number: int, trial) -> int:
        """The RUNNING trial of search trial `number` (asked as `trial`): the queued one if of its params."""
        from optuna.trial import create_trial
        tid, params = self.queued.get(number, (None, None))
        if tid is not None and params == decoded(self.spec, trial.params):
            del self.queued[number]
            self.storage.set_trial_state_values(tid, self.state.RUNNING)
            return tid
        return self.storage.create_new_trial(self.study_id, template_trial=create_trial(
            state=self.state.RUNNING, params=trial.params, distributions=trial.distributions,
            user_attrs={"trial": number}))

    def finish(self, tid: int, rec: dict) -> None:
        for k in (k for k in ("seeds", "error", "traceback") if rec.get(k) is not None):
            self.storage.set_trial_user_attr(tid, k, rec[k])
        ok = rec["status"] == "complete"
        self.storage.set_trial_state_values(tid, self.state.COMPLETE if ok else self.state.FAIL,
                                            [rec["objective"]] if ok else None)

    def requeue(self, number: int, tid: int, params: dict) -> None:
        self.storage.set_trial_state_values(tid, self.state.WAITING)
        self.queued[number] = (tid, params)

    def drop_superseded(self) -> None:
        """Mark FAIL the queued trials the completed search did not propose again."""
        for tid, _ in self.queued.values():
            self.storage.set_trial_user_attr(tid, "error", "superseded: the resumed search proposed other parameters")
            self.storage.set_trial_state_values(tid, self.state.FAIL)
        self.queued.clear()

    def close(self) -> None:
        self.storage.remove_session()
        self.storage.engine.dispose()
