;;; situation.clp - the situation of the epoch: GNSS availability class (very_good / good / little /
;;; none), magnetic disturbance, standstill, gait and the vertical situation (level, stairs,
;;; elevator, escalator). The bridge asserts the a priori situation (class from the best reported
;;; accuracy, standstill from an unchanged step count, running from a cadence over 2.6 steps/s,
;;; level); these rules correct it with what the other rules found.

(defglobal
  ?*situation-very-good-m* = 1.8      ; best usable accuracy for "very good", m
  ?*situation-good-m* = 3.5           ; for "good", m
  ?*situation-run-mps* = 2.8          ; GNSS speed that means running
  ?*situation-run-acc-m* = 5.0
  ;; the barometric vertical speed (averaged over 2 s) of climbing or descending. Stairs: a cadence
  ;; of 1.2-1.8 steps/s on risers of 0.16-0.18 m makes 0.19-0.32 m/s; an escalator 0.25 m/s (0.5 m/s
  ;; at 30 degrees), an elevator 0.6-2.5 m/s. On the flat the average stays below 0.13 m/s on a
  ;; phone (IPIN 2023 dev walks); with the simulated barometers (vienna-tg2, 20 seeds) it reached
  ;; 0.18 m/s in one epoch of 18,000
  ?*situation-vertical-mps* = 0.18
  ?*situation-lift-mps* = 0.5)         ; without steps: faster is an elevator, slower an escalator

(deffunction up-or-down (?v) (if (> ?v 0.0) then "up" else "down"))

(deffunction gnss-fix-usable (?r)
  "TRUE if receiver ?r's fix is not rejected (or its rejection was escaped)"
  (if (any-factp ((?v verdict)) (and (eq ?v:sensor gnss) (= ?v:slot ?r) (eq ?v:escape yes))) then
    (return TRUE))
  (not (any-factp ((?v verdict)) (and (eq ?v:sensor gnss) (= ?v:slot ?r) (eq ?v:verdict reject)))))

(deffunction gnss-fix-low-quality (?r)
  (any-factp ((?v verdict))
    (and (eq ?v:sensor gnss) (= ?v:slot ?r)
         (member$ ?v:code (create$ GNSS_NO_SATELLITES GNSS_FEW_SATELLITES GNSS_HDOP_HIGH GAP_ESCAPE)))))

(deffunction gnss-class-now ()
  "the availability class from the usable fixes of this epoch"
  (bind ?best none)
  (do-for-all-facts ((?f gnss-fix)) (gnss-fix-usable ?f:r)
    (bind ?c (if (gnss-fix-low-quality ?f:r) then little
              else (if (<= ?f:acc ?*situation-very-good-m*) then very_good
              else (if (<= ?f:acc ?*situation-good-m*) then good else little))))
    (if (or (eq ?best none)
            (and (eq ?best little) (neq ?c little))
            (and (eq ?best good) (eq ?c very_good))) then
      (bind ?best ?c)))
  ?best)

(deftemplate situation-gnss-class-done)

(deffunction class-words (?c) (if (eq ?c very_good) then "very good" else ?c))

(defrule situation-gnss-class
  "after the GNSS verdicts: the class from the fixes that are still usable"
  (declare (salience -40))
  (verdict (sensor gnss) (verdict reject|downweight))
  (not (situation-gnss-class-done))
  ?s <- (situation (gnss-class ?old))
  =>
  (assert (situation-gnss-class-done))
  (bind ?new (gnss-class-now))
  (if (neq ?new ?old) then
    (modify ?s (gnss-class ?new))
    (assert (flag (code (sym-cat GNSS_CLASS_ (upcase ?new))) (rule situation-gnss-class)
                  (text (str-cat "GNSS availability is " (class-words ?new) " (not " (class-words ?old)
                                 ") once the doubtful fixes are set aside."))))))

(defrule situation-magnetic-disturbance
  (declare (salience -40))
  ;; `magnetic no` told after the join with the verdict (rare): the situation lands in the
  ;; template's test-free alpha memory instead of one of its own
  ?s <- (situation (magnetic ?mg))
  (verdict (sensor compass) (slot ?c) (code COMPASS_DISTURBED|COMPASS_FIELD_ANOMALY))
  (test (eq ?mg no))
  =>
  (modify ?s (magnetic yes))
  (assert (flag (code MAGNETIC_DISTURBANCE) (rule situation-magnetic-disturbance) (reading "compass")
                (text (str-cat "A magnetic disturbance is near (seen by " (compass-name ?c) "): "
                               "headings are less certain.")))))

(defrule situation-running-gnss
  "a good fix shows running speed although the cadence did not"
  (declare (salience 50))
  (gnss-fix (speed ?v&~nil&:(>= ?v ?*situation-run-mps*)) (acc ?a&:(<= ?a ?*situation-run-acc-m*)))
  ?s <- (situation (gait ?g))
  (test (eq ?g walking))
  =>
  (modify ?s (gait running))
  (assert (flag (code RUNNING) (rule situation-running-gnss)
                (text (str-cat "GNSS shows " (f1 ?v) " m/s: you are running, so steps are longer and "
                               "headings noisier.")))))

(defrule situation-standstill
  (declare (salience 40))
  (situation (standstill yes))
  (not (flag (code STANDSTILL)))
  =>
  (assert (flag (code STANDSTILL) (rule situation-standstill) (reading "steps")
                (text "No steps were counted: you are standing still."))))

(defrule situation-stairs
  "steps while the height changes: stairs, where each step covers one going, not the step length"
  (declare (salience 30))
  (epoch (steps yes) (v-speed ?v&~nil&:(>= (abs ?v) ?*situation-vertical-mps*)))
  ?s <- (situation (standstill no) (vertical level))
  (not (verdict (sensor steps) (code STEPS_MISSED)))
  =>
  (modify ?s (vertical stairs))
  (assert (flag (code STAIRS) (rule situation-stairs) (reading "pressure")
                (text (str-cat "You are walking " (up-or-down ?v) " stairs (the height changes by "
                               (f2 (abs ?v)) " m/s): a step covers one stair's going, not your step "
                               "length.")))))

(defrule situation-lift
  "no steps while the height changes: an elevator (fast) or an escalator (slow, and moving on)"
  ;; before situation-standstill: an escalator is no standstill
  (declare (salience 45))
  (epoch (v-speed ?v&~nil&:(>= (abs ?v) ?*situation-vertical-mps*)))
  ?s <- (situation (standstill yes) (vertical level))
  =>
  (if (>= (abs ?v) ?*situation-lift-mps*) then
    (modify ?s (vertical elevator))
    (assert (flag (code ELEVATOR) (rule situation-lift) (reading "pressure")
                  (text (str-cat "You are in an elevator going " (up-or-down ?v) " (no steps, the height "
                                 "changes by " (f2 (abs ?v)) " m/s): you stay where you are on the "
                                 "map."))))
   else
    (modify ?s (vertical escalator) (standstill no))
    (assert (verdict (sensor steps) (verdict reject) (code STEPS_ESCALATOR) (rule situation-lift)
                     (text (str-cat "No steps on the escalator, yet it carries you: the step counter "
                                    "says nothing about your speed here, so it is not used.")))
            (flag (code ESCALATOR) (rule situation-lift) (reading "pressure")
                  (text (str-cat "You are on an escalator going " (up-or-down ?v) " (no steps, the "
                                 "height changes by " (f2 (abs ?v)) " m/s): you are not taken as "
                                 "standing still."))))))
