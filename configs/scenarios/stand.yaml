# stand: stand still in half-sitting under the balance QP (CoM, contacts, limits, posture).
scenario: stand
