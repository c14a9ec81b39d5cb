;;; templates.clp - the working memory of the WiKaF prefilter (loaded first).
;;;
;;; The C++ bridge (engine/clips/clips_prefilter.cpp) asserts, for every epoch, one `epoch` fact
;;; (the paper's `Epoche`: the sensor slots of the handheld, what the session knows about its past
;;; and whether the Kalman filter predicts, in one fact) and one `situation` fact holding the a
;;; priori situation. Rules answer with `verdict`, `flag` and `reason` facts and may `modify` the
;;; situation. Per reading, it also
;;; asserts `gnss-fix` and `compass-reading`; what concerns both sensors of a kind (their distance,
;;; their disagreement) and the barometers (two numbers each) are in the epoch.
;;;
;;; Units are SI throughout: metres, seconds, radians (azimuths from north, clockwise), hPa.
;;; Sensor slot 0 is instrument A of the paper's Table 1 (eTrex GNSS, HMR 3000 compass,
;;; PTB 220 barometer), slot 1 instrument B (the DRM III module). A reading that is absent has its
;;; presence slot (g0, c0, b0, steps ...) set to `no`; optional values that are unknown are `nil`.

;;; The bridge computes the geometry of each reading (distances, ages, test values); the rules hold
;;; the knowledge: thresholds, which reading to blame, verdicts, sigmas and the words.
;;;
;;; The input templates (epoch, gnss-fix, compass-reading) declare only the slots some rule reads:
;;; the bridge fills every slot a template declares and skips the others. Each slot costs time in
;;; every epoch (CLIPS hashes every float it is given and every field of every fact), so a slot no
;;; rule reads is left out. A new rule that needs more raw data adds the slot here, with one of
;;; these names, and the bridge fills it (units as above):
;;;   epoch: id (client seq), g0-y g0-x g1-y g1-x (local plane, m), c0-az c1-az (raw azimuths,
;;;          rad), steps-count (cumulative), and the slots below
;;;   gnss-fix: course (receiver's course, rad), and the slots below
;;;   compass-reading: h (heading corrected by the learned offset, rad), lag-error (expected lag
;;;          error of a low-pass compass after turns, rad), and the slots below
;;; and, if these templates are defined (each is one more fact per epoch; the bridge then asserts it):
;;;   (deftemplate context (slot profile) (slot epochs-seen) (slot last-t) (slot p-ref)
;;;                        (slot lsteps) (slot step-sigma))      ; s, hPa, previous step count, m
;;;   (deftemplate prediction (slot valid) (slot y) (slot x) (slot cyy) (slot cyx) (slot cxx)
;;;                           (slot heading) (slot heading-sigma) (slot speed) (slot speed-sigma))
;;;                                                            ; yes/no, m, m^2, rad, m/s

(deftemplate epoch "one epoch of all sensors (the paper's Epoche)"
  ;; Slot order matters for speed: CLIPS tests a pattern's slots in this order, so the slots that
  ;; usually decide (test values, changes) come first and those that rarely do (dt) last.
  ;; what the session knows and the filter's prediction (one fact fewer than separate facts)
  (slot profile (default paper-table1))       ; device profile, selects rows of the sigma table
  (slot predicted (default no))               ; yes once the filter is initialised and predicts
  ;; both receivers have a fix: their distance (m), and T = d' (S0 + S1)^-1 d with S = sigma^2 I
  (slot g-pair-d (default nil)) (slot g-pair-t (default nil))
  ;; both compasses have a reading: h0 - h1 wrapped (rad), its sigma
  ;; sqrt(s0^2 + s1^2 + offset sigmas^2 + lag errors^2) (rad), and z = |diff| / sigma
  (slot c-pair-diff (default nil)) (slot c-pair-sigma (default nil)) (slot c-pair-z (default nil))
  ;; barometer A (PTB 220) and B (DRM III): pressure (hPa), its a priori height sigma (m), and the
  ;; change since the last pressure the session saw (hPa, nil: none)
  (slot b0 (default no)) (slot b0-p (default 0.0)) (slot b0-sigma (default 0.0)) (slot b0-change (default nil))
  (slot b1 (default no)) (slot b1-p (default 0.0)) (slot b1-sigma (default 0.0)) (slot b1-change (default nil))
  ;; the barometric vertical speed averaged over about 2 s, after the previous epoch (m/s, up
  ;; positive; nil: no barometer reading fused yet)
  (slot v-speed (default nil))
  ;; step counter: steps since the last epoch that carried a count, normally the previous one
  ;; (nil: unknown), cadence over that span (steps/s, nil: unknown), step length (m), a priori
  ;; sigma of the speed from steps over that span (m/s)
  (slot steps (default no)) (slot steps-delta (default nil))
  (slot cadence (default nil)) (slot step-length (default 0.72)) (slot steps-sigma (default 0.0))
  (slot step-d (default nil))                 ; steps-delta * step-length, m
  (slot step-sigma (default 0.05))            ; 1-sigma of a single step's length, m
  ;; which GNSS receivers and compasses have a reading in this epoch (yes/no)
  (slot g0 (default no)) (slot g1 (default no)) (slot c0 (default no)) (slot c1 (default no))
  (slot t (default 0.0))                      ; epoch time, s
  (slot dt (default 0.0)))                    ; time since the previous epoch, s (0 for the first)

(deftemplate gnss-fix "one per receiver with a fix in this epoch"
  ;; (slot order: as for the epoch, the slots whose tests usually decide come first)
  (slot r)                                    ; receiver slot
  (slot speed (default nil))                  ; receiver's speed (m/s, nil: not reported)
  (slot acc)                                  ; horizontal 1-sigma used (reported, floored), m
  (slot sigma)                                ; a priori per-axis sigma, m
  (slot sats (default nil)) (slot hdop (default nil)) ; satellites used, HDOP (nil: not reported)
  (slot rej (default 0))                      ; this receiver's consecutive rejections so far
  (slot la (default no))                      ; is there a last accepted fix of this receiver?
  (slot la-d (default nil)) (slot la-age (default nil)) ; its distance (m) and age (s)
  (slot rel-sigma (default nil))              ; per-axis sigma of the difference to it, m
  (slot la-prev (default no))                 ; was it accepted in the previous epoch?
  (slot steps-diff (default nil))             ; if so, and the count was read then too: |step-d - la-d|, m
  (slot lf-d (default nil))                   ; distance to the last fix seen (accepted or not), m
  (slot innov-t (default nil))                ; v' (P + R)^-1 v against the prediction (nil: none)
  (slot innov-d (default nil)))               ; distance to the predicted position, m

(deftemplate compass-reading "one per compass with a reading in this epoch"
  (slot s)                                    ; compass slot
  (slot sigma)                                ; a priori sigma, rad
  (slot field (default nil))                  ; total field strength, uT (nil: not given)
  (slot moved (default nil))                  ; |change| since the last reading, rad (nil: none)
  ;; against the filter's predicted reading of this compass (its low-pass state and offset
  ;; included; with model (b) the control compass's own turn is in it), else the predicted heading:
  (slot e-pred (default nil))                 ; reading - predicted reading, wrapped, rad (nil: none)
  (slot z-pred (default nil))                 ; |e-pred| / sqrt(sigma^2 + prediction sigma^2 + lag^2)
  (slot off-sigma (default 0.0))              ; sigma of the learned offset, rad
  ;; against the course of the receiver (course-r) with the best accuracy that reports a course:
  (slot course-r (default nil))
  (slot e-course (default 0.0))               ; |heading - course|, wrapped, rad
  (slot course-speed (default nil)))          ; its speed, m/s

(deftemplate situation "the situation of this epoch; asserted a priori, rules modify it"
  (slot gnss-class (default none))            ; very_good / good / little / none
  (slot magnetic (default no))                ; magnetic disturbance: yes / no
  (slot standstill (default no))              ; yes / no
  (slot gait (default walking))               ; standing / walking / running
  (slot vertical (default level)))            ; level / stairs / elevator / escalator

;;; Rule order (salience): 90-50 refine the a priori situation; 0 checks that assert verdicts;
;;; -10 checks that use other sensors' verdicts; -30 time-gap escapes of rejections; -40 the
;;; situation from the verdicts; -80 the sigma table.

;;; ---- output ----------------------------------------------------------------------------------

(deftemplate verdict "a decision on one reading; the bridge combines all verdicts of a reading"
  (slot sensor)                               ; gnss / compass / pressure / steps
  (slot slot (default 0))                     ; sensor slot (0 = A, 1 = B)
  (slot verdict)                              ; accept / downweight / reject
  (slot sigma (default 0.0))                  ; sigma to use (0 = keep the a priori sigma)
  (slot escape (default no))                  ; yes: overrides rejections (time-gap escape)
  (slot code) (slot rule) (slot text (default "")))

(deftemplate flag "a quality flag of the epoch with a stable code"
  (slot code) (slot rule) (slot reading (default "epoch")) (slot text (default "")))

(deftemplate reason "an explanation that is not a verdict or a flag"
  (slot code) (slot rule) (slot reading (default "epoch")) (slot text (default "")))

;;; ---- the sigma table (rows in sigmas.clp) ---------------------------------------------------

(deftemplate sigma-entry "one row of the situation-dependent stochastic model"
  (slot profile (default paper-table1))       ; device profile; `paper-table1` rows are the fallback
  (slot sensor)                               ; gnss / compass / pressure / steps
  (slot slot (default -1))                    ; sensor slot, -1 = every slot
  (slot situation)                            ; e.g. standing, walking, running, disturbed, little
  (slot sigma (default 0.0))                  ; absolute sigma (unit of the reading), 0 = none
  (slot factor (default 1.0))                 ; factor on the a priori sigma
  (slot note (default "")))

(deffunction sigma-row (?profile ?sensor ?slot ?situation)
  "the sigma-entry for a profile (falling back to the paper-table1 profile), or FALSE"
  (bind ?rows (find-fact ((?e sigma-entry))
                (and (eq ?e:profile ?profile) (eq ?e:sensor ?sensor) (eq ?e:situation ?situation)
                     (or (= ?e:slot ?slot) (= ?e:slot -1)))))
  (if (and (= (length$ ?rows) 0) (neq ?profile paper-table1)) then
    (bind ?rows (find-fact ((?e sigma-entry))
                  (and (eq ?e:profile paper-table1) (eq ?e:sensor ?sensor) (eq ?e:situation ?situation)
                       (or (= ?e:slot ?slot) (= ?e:slot -1))))))
  (if (= (length$ ?rows) 0) then FALSE else (nth$ 1 ?rows)))

(deffunction table-sigma (?profile ?sensor ?slot ?situation ?apriori)
  "the sigma of the table for this situation: max(absolute, factor * a priori); a priori if no row"
  (bind ?row (sigma-row ?profile ?sensor ?slot ?situation))
  (if (eq ?row FALSE) then (return ?apriori))
  (max (fact-slot-value ?row sigma) (* (fact-slot-value ?row factor) ?apriori)))

;;; ---- helpers -----------------------------------------------------------------------------------

(defglobal ?*pi* = 3.141592653589793)

(deffunction wrap (?a) "wraps an angle to (-pi, pi]"
  (bind ?r (- ?a (* 2.0 ?*pi* (round (/ ?a (* 2.0 ?*pi*))))))
  (if (<= ?r (- 0.0 ?*pi*)) then (+ ?r (* 2.0 ?*pi*)) else ?r))

(deffunction gon (?rad) "radians to gon, for texts"
  (* ?rad (/ 200.0 ?*pi*)))

(deffunction f1 (?x) "a number with one decimal, for texts"
  (format nil "%.1f" ?x))

(deffunction f2 (?x) "a number with two decimals, for texts"
  (format nil "%.2f" ?x))

(deffunction hypot (?a ?b) (sqrt (+ (* ?a ?a) (* ?b ?b))))

(deffunction receiver-name (?i) (if (= ?i 0) then "GNSS receiver A" else "GNSS receiver B"))
(deffunction compass-name (?i) (if (= ?i 0) then "compass A (HMR)" else "compass B (DRM)"))
(deffunction barometer-name (?i) (if (= ?i 0) then "barometer A (PTB)" else "barometer B (DRM)"))
