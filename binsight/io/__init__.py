"""Files between the stages: BOP reading and writing, atomic writes, the error every stage raises."""
