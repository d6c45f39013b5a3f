"""The decks the paper's Crazyflie carries: Lighthouse, uSD card, active marker."""
