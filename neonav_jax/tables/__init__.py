"""The tables stage: what the trainers read instead of rendering.

Views rendered once into a table (`views`), the frozen encoder made by a recipe or read from
its file (`encoder`, `encoder_file`, `params_file`), its features of every view (`features`),
and the worlds built of them from a config (`world`: banks, envs, view and feature tables;
`frozen`: the frozen-feature world of a run folder). Below the trainers: nothing here imports
`train`, `evaluation` or a trainer (the imitation recipe's phase is handed in).
"""
