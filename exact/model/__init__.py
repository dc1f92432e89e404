"""The problem: labeled POMDP, tables, secrets, product POMDP, controllers and problems."""
